#!/usr/bin/env python3
"""Vendor the three.js files the web viewer (``/viewer/``, issue 15) loads.

Fetches the pinned npm package ``three`` with ``npm pack`` (the npm registry only), copies
the ES modules the page imports, keeping their paths inside the package so that their
relative imports still work, with the package's LICENSE and package.json, into
``service/static/viewer/vendor/three/``, and writes ``SOURCES.txt`` there with the version,
the npm integrity and every file's SHA-256. The page maps the bare specifier ``three`` to
``build/three.module.js`` with an import map; nothing is built or bundled.

Run from the repository root: ``python tools/vendor_viewer_assets.py``. To upgrade, change
the version below, run it, and run ``python -m pytest -q tests/service/test_viewer_browser.py``.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

from npm_vendor import ROOT, find_npm, npm_pack, write_sources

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


def main() -> int:
    """Re-create ``service/static/viewer/vendor/three`` from the pinned npm package."""
    npm = find_npm()
    if npm is None:
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        unpacked, integrity = npm_pack(npm, NAME, VERSION, Path(tmp), "x")
        shutil.rmtree(DEST, ignore_errors=True)
        for rel in FILES:
            target = DEST / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(unpacked / rel, target)
    licence = json.loads((DEST / "package.json").read_text())["license"]
    write_sources(DEST, "tools/vendor_viewer_assets.py",
                  [[f"npm {NAME}@{VERSION} ({integrity}), licence {licence} (see LICENSE)"]])
    return 0


if __name__ == "__main__":
    sys.exit(main())
