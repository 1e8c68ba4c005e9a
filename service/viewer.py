"""The web viewer (issue 15): ``/viewer/`` serves a page that uploads a part, picks the
target face on it, edits the workspace, submits a plan and follows it over the event stream
(``GET /v1/plans/{id}/events``), and shows the regions, viewpoints, images and robot
reachability of the result; ``/viewer/plans/{id}`` opens a plan directly, and
``/viewer/coverages/{id}`` a coverage (issue 17: its views coloured and labelled by the
targets they see, and the robot tour).

The page is static files shipped in the package (``service/static/viewer/``: HTML, ES
modules, CSS) and three.js vendored from its npm package by ``tools/vendor_viewer_assets.py``
(``vendor/three/``, with its licence and ``SOURCES.txt``). Nothing is loaded from outside the
server and nothing is built at install time. The HTML is the only file not served as it is:
``__VISPLAN_ROOT__`` in it becomes the request's root path, so that the import map and the
API calls work behind a proxy prefix and from the deep-link URL. ``/viewer/defaults.json``
gives the page the defaults a plan request without ``camera``, ``constraints`` and ``roll``
gets, so that its settings start from what the server would use.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

#: The page's files (inside the installed package).
VIEWER_DIR = Path(__file__).resolve().parent / "static" / "viewer"
VIEWER_URL = "/viewer"
#: Where the page's scripts, styles and the vendored three.js are served.
ASSETS_URL = "/viewer/static"
ROOT_PLACEHOLDER = "__VISPLAN_ROOT__"

#: Files the page cannot work without (relative to :data:`VIEWER_DIR`).
REQUIRED = ["index.html", "viewer.css", "main.js", "api.js", "scene.js", "coverage.js",
            "vendor/three/build/three.module.js", "vendor/three/build/three.core.js",
            "vendor/three/examples/jsm/loaders/GLTFLoader.js",
            "vendor/three/examples/jsm/controls/OrbitControls.js",
            "vendor/three/LICENSE", "settings.js"]


@lru_cache(maxsize=1)
def plan_defaults() -> dict[str, Any]:
    """What a plan request that leaves out ``camera``, ``constraints`` and ``roll`` gets:
    ``camera`` as a request's ``camera`` would give it (sensor form: image size, focal
    length and pixel size, lens settings; the body of the default cell's camera and gripper,
    m; principal point at the image centre), ``constraints`` (every one off) and ``roll``
    (rad)."""
    from planner.viewpoints import ViewConstraints
    from service.planning import default_viewpoint_camera

    cam = default_viewpoint_camera().to_dict()
    camera = {k: cam[k] for k in ("name", "width", "height", "focal_length_mm", "pixel_size_mm",
                                  "f_number", "focus_distance_mm", "coc_mm", "body")}
    return {"camera": camera, "constraints": ViewConstraints().to_dict(), "roll": 0.0}


def _missing() -> list[str]:
    return [name for name in REQUIRED if not (VIEWER_DIR / name).is_file()]


def install_viewer(app: FastAPI) -> None:
    """Add ``/viewer/``, ``/viewer/plans/{plan_id}`` (the same page, which opens that plan)
    and the page's assets at ``/viewer/static/`` to ``app``.

    Raises RuntimeError when a file of the page is missing from the package (a broken
    install), rather than serving a page that cannot start.
    """
    missing = _missing()
    if missing:
        raise RuntimeError(f"the viewer files {', '.join(missing)} are missing from "
                           f"{VIEWER_DIR}; reinstall visplan")
    template = (VIEWER_DIR / "index.html").read_text(encoding="utf-8")
    app.mount(ASSETS_URL, StaticFiles(directory=VIEWER_DIR), name="viewer-assets")

    def page(request: Request) -> HTMLResponse:
        root = str(request.scope.get("root_path", "")).rstrip("/")
        return HTMLResponse(template.replace(ROOT_PLACEHOLDER, root),
                            headers={"Cache-Control": "no-cache"})

    @app.get(VIEWER_URL, include_in_schema=False)
    def viewer_redirect(request: Request) -> RedirectResponse:
        """``/viewer`` → ``/viewer/``."""
        root = str(request.scope.get("root_path", "")).rstrip("/")
        return RedirectResponse(f"{root}{VIEWER_URL}/", status_code=307)

    @app.get(VIEWER_URL + "/", include_in_schema=False)
    def viewer_page(request: Request) -> HTMLResponse:
        """The viewer: upload a part, pick the target, plan, look at the result."""
        return page(request)

    @app.get(VIEWER_URL + "/coverages/{coverage_id}", include_in_schema=False)
    def viewer_coverage(coverage_id: str, request: Request) -> HTMLResponse:
        """The viewer opening coverage ``coverage_id`` (issue 17; ``coverage.js``)."""
        return page(request)

    @app.get(VIEWER_URL + "/plans/{plan_id}", include_in_schema=False)
    def viewer_plan(plan_id: str, request: Request) -> HTMLResponse:
        """The viewer opening plan ``plan_id`` (the page reads the id from its URL)."""
        return page(request)

    @app.get(VIEWER_URL + "/defaults.json", include_in_schema=False)
    def viewer_defaults() -> dict[str, Any]:
        """The plan request's defaults the page's settings start from (:func:`plan_defaults`)."""
        return plan_defaults()
