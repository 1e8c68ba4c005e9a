"""What every test folder shares: the ``mesh_dir`` fixture, the markers each folder gives
its tests, and the rule that nothing skips.

Paths (``ROOT``, ``MESH_DIR``, ...) are in ``tests/__init__.py``; the service fixtures (the
shared server) in ``tests/service/conftest.py``. See ``tests/README.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator

import pytest

from tests import MESH_DIR, TESTS_DIR

#: folder under tests/ -> the marker every test in it carries
FOLDER_MARKERS = {"service": "service"}


@pytest.fixture(scope="session")
def mesh_dir() -> Path:
    """Directory of the real part meshes shipped with the tests."""
    return MESH_DIR


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        try:
            folder = Path(str(item.path)).resolve().relative_to(TESTS_DIR).parts[0]
        except ValueError:
            continue
        marker = FOLDER_MARKERS.get(folder)
        if marker:
            item.add_marker(marker)


# A test that skips, say because PostgreSQL, Chromium, node or check_urdf is missing, would
# pass the suite silently; here a skip is a failure that names the reason. (Deselecting with
# -m is still possible: that is not a skip.)
_NO_SKIP = "skipped, and this suite does not skip (a missing service or tool is a failure): "


def _skip_reason(longrepr: Any) -> str:
    return str(longrepr[2]) if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    rep = outcome.get_result()  # type: ignore[attr-defined]
    if rep.skipped and not hasattr(rep, "wasxfail"):
        rep.outcome = "failed"
        rep.longrepr = _NO_SKIP + _skip_reason(rep.longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> Iterator[None]:
    outcome = yield
    rep = outcome.get_result()  # type: ignore[attr-defined]
    if rep.skipped:
        rep.outcome = "failed"
        rep.longrepr = _NO_SKIP + _skip_reason(rep.longrepr)
