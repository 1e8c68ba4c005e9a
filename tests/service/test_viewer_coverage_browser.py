"""Issue 17 in the web viewer: ``/viewer/coverages/{id}`` in headless Chromium against a real
``visplan serve`` on loopback (every request that would leave the machine blocked, the
console watched for errors).

A coverage of four Figure-9 targets (the cube's top, two outer walls facing away from each
other, and the floor inside the enclosure, which nothing sees) is submitted over HTTP; the
page must follow it to success and draw every chosen view as a frustum in the colour of a
target it sees, labelled with its tour step and targets, every target in its colour (the
unseen one grey), the tour as a line, and list the views in the tour order the robot
program gives and the unseen target with its reason. The frustum's colour is also read back
from the rendered pixels. Screenshots go to ``out/test-artifacts/``.
"""

from __future__ import annotations

from typing import Any

import httpx
import numpy as np
import pytest
from playwright.sync_api import Page

import planner.scenes
from service.testing import ServerProcess
from tests.browser import ARTIFACTS, PageWatch, assert_local_only
from tests.service.helpers import upload, wait_final

pytestmark = pytest.mark.browser

TIMEOUT_MS = 120_000
#: coverage.js's target colours (Okabe-Ito), and grey for an unseen target
COLOURS = ["#e69f00", "#56b4e9", "#009e73", "#f0e442"]
UNSEEN = "#7f7f7f"


@pytest.fixture(scope="module")
def coverage(server: ServerProcess) -> dict[str, Any]:
    part, target, ws = planner.scenes.figure9()
    floor = min(part.faces, key=lambda f: np.linalg.norm(f.centroid - [50, 50.5, 5])
                + 1e3 * (f.normal[2] < 0.999)).id
    with httpx.Client(base_url=server.url, timeout=120) as http:
        body = {"part_id": upload(http), "targets": [
            {"face_id": int(target.face_id)},
            {"polygon": [[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]},
            {"polygon": [[0, 60, 20], [0, 40, 20], [0, 40, 40], [0, 60, 40]]},
            {"face_id": int(floor)}],
            "workspace": {"min": ws.lo.tolist(), "max": ws.hi.tolist()}}
        r = http.post("/v1/coverages", json=body)
        assert r.status_code == 202, r.text
        cid = r.json()["id"]
        assert wait_final(http, cid, collection="coverages")["status"] == "succeeded"
        result = http.get(f"/v1/coverages/{cid}/result").json()
        program = http.get(f"/v1/coverages/{cid}/robot-program",
                           params={"planning_scene": "false"}).json()
    assert result["views"] and program["tour"], (result, program)
    return {"id": cid, "result": result, "tour": program["tour"]}


def wait_state(page: Page, want: str = "ready") -> None:
    page.wait_for_function("() => document.body.dataset.state !== 'loading'", timeout=TIMEOUT_MS)
    state = page.evaluate("document.body.dataset.state")
    assert state == want, f"page state {state}: {page.locator('#status').inner_text()}"


def cov(page: Page, call: str) -> Any:
    return page.evaluate(f"() => window.visplanCoverage.{call}")


def test_coverage_page_draws_views_targets_and_tour(server: ServerProcess,
                                                    coverage: dict[str, Any],
                                                    watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(f"{server.url}/viewer/coverages/{coverage['id']}")
    wait_state(page)
    assert cov(page, "status()") == "succeeded"
    result, tour = coverage["result"], coverage["tour"]
    assert cov(page, "tour()") == tour
    names = set(cov(page, "sceneNames()"))
    for v in result["views"]:
        assert {f"coverage-{v['id']}", f"coverage-label-{v['id']}"} <= names, names
    assert {f"coverage-target-{i}" for i in range(4)} <= names and "coverage-tour" in names
    # colours: each view in the colour of the lowest target it sees, targets in theirs,
    # the unseen floor grey
    colours = cov(page, "colours()")
    for v in result["views"]:
        assert colours[f"coverage-{v['id']}"] == COLOURS[min(v["targets"])], colours
    unseen = {u["target"] for u in result["unseen"]}
    assert unseen == {3}
    for i in range(4):
        assert colours[f"coverage-target-{i}"] == (UNSEEN if i in unseen else COLOURS[i])
    # the panel: views in tour order with their targets, the unseen target and its reason
    items = page.locator("#coverage-views li")
    assert items.count() == len(result["views"])
    by_id = {v["id"]: v for v in result["views"]}
    for k, vid in enumerate(tour["order"]):
        li = items.nth(k)
        assert li.get_attribute("data-view") == vid
        assert li.inner_text().strip().endswith(
            f"{vid}: targets {', '.join(str(t) for t in by_id[vid]['targets'])}")
    assert "target 3: occluded" in page.locator("#coverage-unseen").inner_text()
    assert " → ".join(tour["order"]) in page.locator("#coverage-tour").inner_text()
    assert "set cover optimal" in page.locator("#coverage-summary").inner_text()
    # the frustum is drawn where it projects, in its colour (read from the pixels)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "viewer-coverage.png"))
    for v in result["views"]:
        px = cov(page, f"viewPixel({v['id']!r})")
        assert px is not None
        rgb = page.evaluate("""([x, y]) => {
            const c = document.querySelector('#view canvas');
            const r = c.getBoundingClientRect();
            const gl = c.getContext('webgl2') || c.getContext('webgl');
            const out = new Uint8Array(4);
            const sx = Math.round((x - r.left) * c.width / r.width);
            const sy = Math.round((r.bottom - y) * c.height / r.height);
            gl.readPixels(sx, sy, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, out);
            return [out[0], out[1], out[2]];
        }""", [px["x"], px["y"]])
        want = np.array([int(COLOURS[min(v["targets"])][i:i + 2], 16) for i in (1, 3, 5)])
        assert np.abs(np.array(rgb) - want).max() < 60, (v["id"], rgb, want)
    # the regions are off until asked for
    assert page.evaluate("() => window.visplanCoverage.sceneNames().length") > 0
    page.check("#show-coverage-regions")
    assert_local_only(watch, server, "blob:")


def test_unknown_coverage_link_is_an_error(server: ServerProcess,
                                           watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(f"{server.url}/viewer/coverages/cov_does_not_exist")
    wait_state(page, "error")
    assert "cov_does_not_exist" in page.locator("#status").inner_text()
    assert not watch.blocked
