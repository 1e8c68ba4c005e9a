"""What the vendoring scripts share (``vendor_docs_assets.py``, ``vendor_viewer_assets.py``):
fetch a pinned npm package with ``npm pack`` (the npm registry only, nothing built or run),
and write the ``SOURCES.txt`` that lists where the vendored files came from and their SHA-256
(the tests compare the files against it).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def find_npm() -> str | None:
    """The npm command, or None after saying that it is needed."""
    npm = shutil.which("npm")
    if npm is None:
        print("npm is needed (Node.js)", file=sys.stderr)
    return npm


def npm_pack(npm: str, name: str, version: str, tmp: Path, folder: str) -> tuple[Path, str]:
    """Fetch ``name@version`` into ``tmp`` and unpack it under ``tmp/folder``; the unpacked
    package's folder and the package's npm integrity."""
    out = subprocess.run([npm, "pack", "--json", f"{name}@{version}"], cwd=tmp,
                         check=True, capture_output=True, text=True).stdout
    info = json.loads(out)[0]
    with tarfile.open(tmp / info["filename"]) as tar:
        tar.extractall(tmp / folder, filter="data")
    return tmp / folder / "package", str(info["integrity"])


def write_sources(dest: Path, script: str, sections: list[list[str]]) -> None:
    """Write ``dest/SOURCES.txt``: who vendored it, the ``sections`` (each followed by a blank
    line), then the SHA-256 of every file under ``dest``; and print it."""
    lines = [f"Vendored by {script} from the npm registry; do not edit by hand.", ""]
    for section in sections:
        lines += [*section, ""]
    for path in sorted(p for p in dest.rglob("*") if p.is_file() and p.name != "SOURCES.txt"):
        lines.append(f"{sha256(path)}  {path.relative_to(dest)}")
    (dest / "SOURCES.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print((dest / "SOURCES.txt").read_text())
