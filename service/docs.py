"""Interactive API docs (``/docs``: Swagger UI, ``/redoc``: ReDoc) served entirely by the
service, with no request to a CDN: plant networks often have no internet (issue 18).

The Swagger UI and ReDoc bundles are vendored from their npm packages into
``service/static/docs/`` by ``tools/vendor_docs_assets.py`` (versions, npm integrity and the
SHA-256 of every file: ``service/static/docs/SOURCES.txt``; licences beside the files) and
shipped as package data. :func:`install_docs` wires them the way FastAPI documents
self-hosted docs assets: the app is built with ``docs_url=None, redoc_url=None``, the assets
folder is mounted with :class:`~starlette.staticfiles.StaticFiles`, and the pages come from
:func:`~fastapi.openapi.docs.get_swagger_ui_html` / :func:`~fastapi.openapi.docs.get_redoc_html`
with local URLs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.openapi.docs import (get_redoc_html, get_swagger_ui_html,
                                  get_swagger_ui_oauth2_redirect_html)
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

#: The vendored assets (inside the installed package).
ASSETS_DIR = Path(__file__).resolve().parent / "static" / "docs"
#: Where they are served.
ASSETS_URL = "/static/docs"
DOCS_URL = "/docs"
REDOC_URL = "/redoc"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"

#: Every file a docs page loads, relative to :data:`ASSETS_DIR`.
SWAGGER_JS = "swagger-ui/swagger-ui-bundle.js"
SWAGGER_CSS = "swagger-ui/swagger-ui.css"
REDOC_JS = "redoc/redoc.standalone.js"
FAVICON = "swagger-ui/favicon-32x32.png"

#: Swagger UI settings on top of FastAPI's defaults: no online validator badge (it would
#: call validator.swagger.io), and the Bearer key kept in the tab only (not localStorage).
SWAGGER_UI_PARAMETERS: dict[str, Any] = {
    "validatorUrl": None,
    "persistAuthorization": False,
    "displayRequestDuration": True,
}


def _missing_assets() -> list[str]:
    return [name for name in (SWAGGER_JS, SWAGGER_CSS, REDOC_JS, FAVICON)
            if not (ASSETS_DIR / name).is_file()]


def install_docs(app: FastAPI) -> None:
    """Add ``/docs``, ``/docs/oauth2-redirect``, ``/redoc`` and the ``/static/docs`` assets to
    ``app``, which must have been built with ``docs_url=None, redoc_url=None``.

    Raises RuntimeError when the app still has FastAPI's CDN docs routes, or when an asset
    file is missing from the package (a broken install), rather than serving a blank page.
    """
    if app.docs_url is not None or app.redoc_url is not None:
        raise RuntimeError("build the FastAPI app with docs_url=None, redoc_url=None: its "
                           "default docs pages load their scripts from a CDN")
    missing = _missing_assets()
    if missing:
        raise RuntimeError(f"the docs assets {', '.join(missing)} are missing from "
                           f"{ASSETS_DIR}; reinstall visplan")
    app.mount(ASSETS_URL, StaticFiles(directory=ASSETS_DIR), name="docs-assets")

    def prefix(request: Request) -> str:
        return str(request.scope.get("root_path", "")).rstrip("/")

    @app.get(DOCS_URL, include_in_schema=False)
    def swagger_ui(request: Request) -> HTMLResponse:
        """Swagger UI on /openapi.json, with every script, style and icon from this server."""
        root = prefix(request)
        return get_swagger_ui_html(
            openapi_url=root + str(app.openapi_url), title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{root}{ASSETS_URL}/{SWAGGER_JS}",
            swagger_css_url=f"{root}{ASSETS_URL}/{SWAGGER_CSS}",
            swagger_favicon_url=f"{root}{ASSETS_URL}/{FAVICON}",
            oauth2_redirect_url=root + OAUTH2_REDIRECT_URL,
            swagger_ui_parameters=SWAGGER_UI_PARAMETERS)

    @app.get(OAUTH2_REDIRECT_URL, include_in_schema=False)
    def swagger_ui_redirect() -> HTMLResponse:
        """Swagger UI's OAuth2 redirect page (FastAPI's, no external asset)."""
        return get_swagger_ui_oauth2_redirect_html()

    @app.get(REDOC_URL, include_in_schema=False)
    def redoc(request: Request) -> HTMLResponse:
        """ReDoc on /openapi.json, without Google Fonts (system fonts instead)."""
        root = prefix(request)
        return get_redoc_html(
            openapi_url=root + str(app.openapi_url), title=f"{app.title} - ReDoc",
            redoc_js_url=f"{root}{ASSETS_URL}/{REDOC_JS}",
            redoc_favicon_url=f"{root}{ASSETS_URL}/{FAVICON}", with_google_fonts=False)
