"""visplan's tests: a package, so that the folders' modules have distinct names
(``tests.planner.test_x``) and helpers are imported as ``from tests import oracle``.

Paths every folder uses are here, so that no test file works them out from its own place.
See ``tests/README.md`` for what goes where.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

TESTS_DIR = Path(__file__).resolve().parent
#: The repository root (where pyproject.toml is).
ROOT = TESTS_DIR.parent
#: The real part meshes (MIT licence, from the trimesh project).
MESH_DIR = TESTS_DIR / "data" / "meshes"
#: The Khronos glTF validator's command-line wrapper (node).
VALIDATE_GLTF_JS = TESTS_DIR / "tools" / "validate_gltf.js"


def assert_valid_gltf_file(path: str | Path) -> dict[str, Any]:
    """Run the Khronos glTF validator (``tests/tools/validate_gltf.js``, node) on a GLB file,
    fail unless it reports no errors, and return its report."""
    report = subprocess.run(["node", str(VALIDATE_GLTF_JS), str(path)],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stdout[-2000:] + report.stderr[-2000:]
    out: dict[str, Any] = json.loads(report.stdout)
    assert out["issues"]["numErrors"] == 0, out["issues"]
    return out


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs: a zombie (dead, its parent, say a forkserver, has not
    reaped it yet) counts as gone."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
