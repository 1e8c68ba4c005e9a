#!/usr/bin/env python3
"""Vendor the three.js files the web viewer (``/viewer/``, issue 15) loads.

Fetches the pinned npm package ``three`` with ``npm pack`` (the npm registry only), copies
the ES modules the page imports, keeping their paths inside the package so that their
relative imports still work, with the package's LICENSE and package.json, into
``service/static/viewer/vendor/three/``, and writes ``SOURCES.txt`` there with the version,
the npm integrity and every file's SHA-256. The page maps the bare specifier ``three`` to
``build/three.module.js`` with an import map; nothing is built or bundled.

Run from the repository root: ``python tools/vendor_viewer_assets.py``. To upgrade, change
the version below, run it, and run ``python -m pytest -q tests/test_viewer_browser.py``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEST = ROOT / "service" / "static" / "viewer" / "vendor" / "three"

NAME, VERSION = "three", "0.187.0"
#: Paths inside the package that are copied (the modules the viewer imports and theirs).
FILES = [
    "LICENSE", "package.json",
    "build/three.module.js", "build/three.core.js",
    "examples/jsm/loaders/GLTFLoader.js",
    "examples/jsm/utils/BufferGeometryUtils.js",
    "examples/jsm/utils/SkeletonUtils.js",
    "examples/jsm/controls/OrbitControls.js",
]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def main() -> int:
    """Re-create ``service/static/viewer/vendor/three`` from the pinned npm package."""
    npm = shutil.which("npm")
    if npm is None:
        print("npm is needed (Node.js)", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([npm, "pack", "--json", f"{NAME}@{VERSION}"], cwd=tmp,
                             check=True, capture_output=True, text=True).stdout
        info = json.loads(out)[0]
        with tarfile.open(Path(tmp) / info["filename"]) as tar:
            tar.extractall(Path(tmp) / "x", filter="data")
        shutil.rmtree(DEST, ignore_errors=True)
        for rel in FILES:
            target = DEST / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(Path(tmp) / "x" / "package" / rel, target)
    licence = json.loads((DEST / "package.json").read_text())["license"]
    lines = ["Vendored by tools/vendor_viewer_assets.py from the npm registry; do not edit by "
             "hand.", "",
             f"npm {NAME}@{VERSION} ({info['integrity']}), licence {licence} (see LICENSE)", ""]
    for path in sorted(p for p in DEST.rglob("*") if p.is_file() and p.name != "SOURCES.txt"):
        lines.append(f"{_sha256(path)}  {path.relative_to(DEST)}")
    (DEST / "SOURCES.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print((DEST / "SOURCES.txt").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
