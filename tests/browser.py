"""Headless Chromium for the browser tests: Debian's ``/usr/bin/chromium`` driven by
Playwright (no browser download), with every request that would leave the machine blocked
and recorded, and every console error and page error recorded.

A missing browser or Playwright makes the tests fail, not skip: ``.ci/run`` installs
Debian's ``chromium`` and ``pip install -e ".[test]"`` installs Playwright.
"""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

CHROMIUM = os.environ.get("VISPLAN_CHROMIUM", "/usr/bin/chromium")
ROOT = Path(__file__).resolve().parent.parent
#: Screenshots and other files a person may want to look at after a run.
ARTIFACTS = Path(os.environ.get("VISPLAN_TEST_ARTIFACTS", ROOT / "out" / "test-artifacts"))


def is_loopback(url: str) -> bool:
    """True for URLs whose host is this machine (127.0.0.0/8, ::1, localhost) and for
    URLs with no host at all (data:, blob:, about:)."""
    parts = urlsplit(url)
    if parts.scheme in ("data", "blob", "about"):
        return True
    host = parts.hostname
    if host is None:
        return False
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class PageWatch:
    """What one browser context did: all requests, those blocked, console errors."""

    requests: list[str] = field(default_factory=list)
    blocked: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    def problems(self) -> list[str]:
        """Everything that should not have happened, as readable lines."""
        return ([f"left the machine: {u}" for u in self.blocked]
                + [f"request failed: {u}" for u in self.failed]
                + [f"console: {e}" for e in self.errors])


def launch(playwright: Any) -> Any:
    """Headless Chromium from :data:`CHROMIUM`; raises with the fix when it is missing."""
    if not Path(CHROMIUM).is_file():
        raise RuntimeError(f"{CHROMIUM} is missing: install Debian's chromium package "
                           f"(apt-get install -y chromium; .ci/run does it)")
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True,
                                      args=["--no-sandbox"])


def watched_page(browser: Any, **context_args: Any) -> tuple[Any, PageWatch]:
    """A new page in its own context whose non-loopback requests are aborted and recorded,
    and whose console errors, uncaught page errors and failed requests are recorded."""
    context = browser.new_context(**context_args)
    watch = PageWatch()

    def route(r: Any) -> None:
        url = r.request.url
        watch.requests.append(url)
        if is_loopback(url):
            r.continue_()
        else:
            watch.blocked.append(url)
            r.abort("internetdisconnected")

    context.route("**/*", route)
    page = context.new_page()
    page.on("console", lambda m: watch.errors.append(f"{m.type}: {m.text}")
            if m.type == "error" else None)
    page.on("pageerror", lambda e: watch.errors.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: watch.failed.append(f"{r.url} ({r.failure})")
            if is_loopback(r.url) else None)
    return page, watch


def screenshot(page: Any, name: str) -> Path:
    """Save a screenshot of ``page`` as :data:`ARTIFACTS`/``name``; fail if it is blank-small."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / name
    page.screenshot(path=str(path))
    assert path.stat().st_size > 10_000, f"{path} is suspiciously small"
    return path


def assert_local_only(watch: PageWatch, server: Any, *also: str) -> None:
    """Nothing went wrong on the page (:meth:`PageWatch.problems`), and every request it made
    went to ``server`` (anything with a ``url``) or starts with one of ``also`` ("blob:")."""
    assert not watch.problems(), "\n".join(watch.problems())
    assert watch.requests and all(u.startswith((server.url, *also)) for u in watch.requests), \
        watch.requests
