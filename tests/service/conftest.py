"""Fixtures of the service tests (every test here carries the ``service`` marker, given by
``tests/conftest.py``).

``server`` is one real ``visplan serve`` (uvicorn in a subprocess, default settings, two
workers, its own data folder) shared by the whole test run; ``http`` and ``client`` talk to
it, ``fig9_part`` is the Figure-9 part uploaded to it. Tests on it must not depend on a fresh
server: a part may already be known (200 rather than 201), other plans may be listed.

A module that needs other settings (API keys, tiny limits, slowed or killed jobs, a fuzzer
that deletes) starts a server of its own, overriding ``server`` (and ``http``) at module
scope, and says why in the fixture's docstring.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator

import httpx
import numpy as np
import pytest

from service.client import Client
from service.testing import ServerProcess
from tests.service.helpers import figure9_stl


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """The shared server: default settings, two workers."""
    with ServerProcess(tmp_path_factory.mktemp("shared-server") / "data", workers=2) as srv:
        yield srv


@pytest.fixture(scope="session")
def http(server: ServerProcess) -> Iterator[httpx.Client]:
    """An httpx client on the shared server."""
    with httpx.Client(base_url=server.url, timeout=120) as c:
        yield c


@pytest.fixture(scope="session")
def client(server: ServerProcess) -> Iterator[Client]:
    """visplan's Python client on the shared server."""
    with Client(server.url) as c:
        yield c


@pytest.fixture(scope="session")
def fig9_stl() -> bytes:
    """The Figure-9 part as STL bytes."""
    return figure9_stl()


@pytest.fixture(scope="session")
def fig9_part(http: httpx.Client) -> dict[str, Any]:
    """The Figure-9 part uploaded (mm) to the shared server: its PartInfo JSON."""
    r = http.post("/v1/parts", params={"filename": "figure9.stl", "units": "mm"},
                  content=figure9_stl(), headers={"Content-Type": "application/octet-stream"})
    assert r.status_code in (200, 201), r.text
    body: dict[str, Any] = r.json()
    return body


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Headless Chromium (``tests/browser.py``: Debian's, through Playwright), one per module:
    Playwright's sync API holds an event loop while it runs, which would break the
    ``asyncio.run`` of later modules if the browser lived for the whole session."""
    from playwright.sync_api import sync_playwright

    from tests.browser import launch

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture(scope="module")
def figure9(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, np.ndarray]:
    """The Figure-9 part as an STL file, its target face id and that face's centroid (the
    viewer's browser tests)."""
    import planner
    import planner.scenes

    path = tmp_path_factory.mktemp("f9") / "figure9.stl"
    mesh = planner.scenes.figure9_mesh()
    path.write_bytes(bytes(mesh.export(file_type="stl")))
    part = planner.load_part(path.read_bytes(), file_type="stl", units="mm")
    face = int(planner.scenes.figure9_target_face(part))
    centroid = next(f.centroid for f in part.faces if f.id == face)
    return path, face, np.asarray(centroid, float)


@pytest.fixture
def watched(browser: Any) -> Iterator[tuple[Any, Any]]:
    """A new page of ``browser`` whose requests and console are watched
    (``tests.browser.watched_page``), with downloads accepted; closed afterwards."""
    from tests.browser import watched_page

    page, watch = watched_page(browser, viewport={"width": 1400, "height": 900},
                               accept_downloads=True)
    # Playwright turns file-chooser interception on, without waiting, when the first
    # listener is added: a key press right after expect_file_chooser() could beat it and
    # open a real (invisible) chooser. A listener from the start keeps it on.
    page.on("filechooser", lambda chooser: None)
    page.evaluate("1")  # a round trip: the interception request has been sent
    yield page, watch
    page.context.close()
