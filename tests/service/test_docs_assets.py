"""Issue 18: the vendored Swagger UI and ReDoc files are the ones SOURCES.txt lists, carry
their licences, and a non-editable install (a wheel) ships them."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest
from fastapi import FastAPI

from service import docs
from tests.service.helpers import wheel_files

PAGE_ASSETS = (docs.SWAGGER_JS, docs.SWAGGER_CSS, docs.REDOC_JS, docs.FAVICON)


def listed() -> dict[str, str]:
    """``SOURCES.txt``'s SHA-256 lines: file -> digest."""
    text = (docs.ASSETS_DIR / "SOURCES.txt").read_text()
    return {m.group(2): m.group(1)
            for m in re.finditer(r"^([0-9a-f]{64})  (\S+)$", text, re.MULTILINE)}


def test_vendored_files_match_sources_and_carry_licences() -> None:
    sums = listed()
    on_disk = sorted(str(p.relative_to(docs.ASSETS_DIR)) for p in docs.ASSETS_DIR.rglob("*")
                     if p.is_file() and p.name != "SOURCES.txt")
    assert sorted(sums) == on_disk
    for name, digest in sums.items():
        assert hashlib.sha256((docs.ASSETS_DIR / name).read_bytes()).hexdigest() == digest, name
    text = (docs.ASSETS_DIR / "SOURCES.txt").read_text()
    for folder, package in (("swagger-ui", "swagger-ui-dist@5."), ("redoc", "redoc@2.")):
        assert f"{folder}/: npm {package}" in text
        assert (docs.ASSETS_DIR / folder / "LICENSE").stat().st_size > 500
    for name in PAGE_ASSETS:
        assert name in sums
    # The one patch: ReDoc's sidebar logo came from a CDN.
    assert "cdn.redoc.ly" not in (docs.ASSETS_DIR / docs.REDOC_JS).read_text()


def test_install_docs_refuses_fastapis_cdn_pages() -> None:
    with pytest.raises(RuntimeError, match="docs_url=None"):
        docs.install_docs(FastAPI())
    app = FastAPI(docs_url=None, redoc_url=None)
    docs.install_docs(app)
    paths = {getattr(r, "path", None) for r in app.routes}
    assert {"/docs", "/redoc", "/docs/oauth2-redirect", "/static/docs"} <= paths


def test_wheel_ships_the_docs_assets(tmp_path: Path) -> None:
    """Build the wheel from a copy of the sources (pip, isolated build) and look inside."""
    names = wheel_files(tmp_path)
    for name in [*PAGE_ASSETS, "SOURCES.txt", "swagger-ui/LICENSE", "swagger-ui/NOTICE",
                 "redoc/LICENSE"]:
        assert f"service/static/docs/{name}" in names, name
    assert "service/docs.py" in names
