"""Issue 15: the viewer's files and the vendored three.js are the ones SOURCES.txt lists,
carry the licence, every module the page imports is there, install_viewer refuses a broken
install, and a non-editable install (a wheel) ships every file of the page."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest
from fastapi import FastAPI

from service import viewer
from tests.service.helpers import wheel_files

THREE = viewer.VIEWER_DIR / "vendor" / "three"


def test_vendored_three_matches_sources_and_carries_its_licence() -> None:
    text = (THREE / "SOURCES.txt").read_text()
    sums = {m.group(2): m.group(1)
            for m in re.finditer(r"^([0-9a-f]{64})  (\S+)$", text, re.MULTILINE)}
    on_disk = sorted(str(p.relative_to(THREE)) for p in THREE.rglob("*")
                     if p.is_file() and p.name != "SOURCES.txt")
    assert sorted(sums) == on_disk
    for name, digest in sums.items():
        assert hashlib.sha256((THREE / name).read_bytes()).hexdigest() == digest, name
    assert "npm three@0.187.0 (sha512-" in text and "licence MIT" in text
    assert "MIT License" in (THREE / "LICENSE").read_text()


def test_every_relative_import_resolves() -> None:
    """The page's modules and three's import only 'three', 'three/addons/...' (the import
    map) or relative files that exist: nothing from a CDN."""
    importmap = (viewer.VIEWER_DIR / "index.html").read_text()
    assert '"three": "__VISPLAN_ROOT__/viewer/static/vendor/three/build/three.module.js"' \
        in importmap
    pattern = re.compile(r"""(?:^|\n)\s*(?:import|export)\b[^'";]*?from\s*['"]([^'"]+)['"]""")
    for js in viewer.VIEWER_DIR.rglob("*.js"):
        for spec in pattern.findall(js.read_text(encoding="utf-8")):
            if spec == "three":
                continue
            if spec.startswith("three/addons/"):
                target = THREE / "examples" / "jsm" / spec.removeprefix("three/addons/")
            else:
                assert spec.startswith("."), (js, spec)
                target = (js.parent / spec).resolve()
            assert target.is_file(), (js, spec)
    for own in [*viewer.VIEWER_DIR.glob("*.js"), *viewer.VIEWER_DIR.glob("*.html"),
                *viewer.VIEWER_DIR.glob("*.css")]:
        text = own.read_text(encoding="utf-8")
        assert "http://" not in text and "https://" not in text, own


def test_install_viewer_mounts_the_page_and_refuses_missing_files(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    app = FastAPI()
    viewer.install_viewer(app)
    paths = {getattr(r, "path", None) for r in app.routes}
    assert {"/viewer", "/viewer/", "/viewer/plans/{plan_id}", "/viewer/static"} <= paths
    monkeypatch.setattr(viewer, "VIEWER_DIR", tmp_path)
    with pytest.raises(RuntimeError, match="index.html"):
        viewer.install_viewer(FastAPI())


def test_wheel_ships_the_viewer(tmp_path: Path) -> None:
    """Build the wheel from a copy of the sources (pip, isolated build) and look inside."""
    names = wheel_files(tmp_path)
    files = [p for p in viewer.VIEWER_DIR.rglob("*") if p.is_file()]
    assert len(files) >= len(viewer.REQUIRED)
    for path in files:
        name = f"service/static/viewer/{path.relative_to(viewer.VIEWER_DIR)}"
        assert name in names, name
    assert "service/viewer.py" in names
