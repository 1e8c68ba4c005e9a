#!/usr/bin/env python3
"""Vendor the Swagger UI and ReDoc bundles that ``/docs`` and ``/redoc`` serve (issue 18).

Fetches the pinned npm packages with ``npm pack`` (the npm registry only), copies the files
the pages load with the packages' licence files into ``service/static/docs/``, applies the
one patch listed in :data:`PATCHES`, and writes ``service/static/docs/SOURCES.txt`` with each
package's version, its npm integrity and every file's SHA-256.

Run from the repository root: ``python tools/vendor_docs_assets.py``. To upgrade, change the
versions below, run it, and run ``python -m pytest -q tests/service/test_docs_browser.py``.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

from npm_vendor import ROOT, find_npm, npm_pack, sha256, write_sources

DEST = ROOT / "service" / "static" / "docs"

#: npm package, version, destination folder, files copied (paths inside the package).
PACKAGES: list[tuple[str, str, str, list[str]]] = [
    ("swagger-ui-dist", "5.36.0", "swagger-ui",
     ["swagger-ui-bundle.js", "swagger-ui-bundle.js.LICENSE.txt", "swagger-ui.css",
      "favicon-32x32.png", "LICENSE", "NOTICE", "package.json"]),
    # ReDoc 2: the major version FastAPI's get_redoc_html is written for.
    ("redoc", "2.5.4", "redoc",
     ["bundles/redoc.standalone.js", "bundles/redoc.standalone.js.LICENSE.txt", "LICENSE",
      "package.json"]),
]

#: (file under DEST, text replaced, replacement, why). Each must match exactly once.
PATCHES: list[tuple[str, str, str, str]] = [
    ("redoc/redoc.standalone.js",
     'e?n.createElement("img",{alt:"redocly logo",onError:()=>t(!1),'
     'src:"https://cdn.redoc.ly/redoc/logo-mini.svg"}):null',
     "null",
     "the sidebar's 'API docs by Redocly' logo image is loaded from cdn.redoc.ly (ReDoc has "
     "no option to turn it off); the image is dropped, the text link stays"),
]


def main() -> int:
    """Re-create ``service/static/docs`` from the pinned npm packages."""
    npm = find_npm()
    if npm is None:
        return 1
    packages = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, version, folder, files in PACKAGES:
            unpacked, integrity = npm_pack(npm, name, version, Path(tmp), folder)
            target = DEST / folder
            shutil.rmtree(target, ignore_errors=True)
            target.mkdir(parents=True)
            for f in files:
                shutil.copyfile(unpacked / f, target / Path(f).name)
            packages.append(f"{folder}/: npm {name}@{version} ({integrity}), "
                            f"licence {json.loads((target / 'package.json').read_text())['license']}"
                            f" (see {folder}/LICENSE)")
    patched = []
    for rel, old, new, why in PATCHES:
        path = DEST / rel
        text = path.read_text(encoding="utf-8")
        if text.count(old) != 1:
            print(f"patch for {rel} matches {text.count(old)} times, not once: review it for "
                  f"the new version", file=sys.stderr)
            return 1
        before = sha256(path)
        path.write_text(text.replace(old, new), encoding="utf-8")
        patched.append(f"patched {rel} (upstream sha256 {before}): {why}")
    write_sources(DEST, "tools/vendor_docs_assets.py", [packages, patched])
    return 0


if __name__ == "__main__":
    sys.exit(main())
