"""Issue 15: the web viewer at ``/viewer/`` in headless Chromium against a real
``visplan serve`` on loopback, with every request that would leave the machine blocked and
recorded, and the console watched for errors.

The Figure-9 part is uploaded through the page's file chooser; a real click on the pixel
where the cube's top face is seen (through the enclosure's hole, from the "Top" view) must
select the target face; the plan is submitted from the page and followed over the event
stream to success; the viewing region's mesh and the viewpoint frusta must be in the scene;
a viewpoint clicked in the 3-D view shows its image, clearance and robot reachability; the
downloads answer. The same with API keys on (the page asks for the key, keeps it in
sessionStorage only, and sends it on every call, the event stream included), and the deep
link ``/viewer/plans/{id}``. Screenshots of each state go to ``out/test-artifacts/``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Iterator

import httpx
import numpy as np
import pytest
import trimesh
from playwright.sync_api import Page

import planner
import planner.scenes
from service.testing import ServerProcess
from tests.browser import PageWatch, assert_local_only, screenshot

pytestmark = pytest.mark.browser

API_KEY = "viewer-test-key-41c9"
TIMEOUT_MS = 120_000


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of its own with API keys on (the page must ask for one); the other tests
    use the shared ``server``."""
    with ServerProcess(tmp_path_factory.mktemp("viewer-keys") / "data", workers=1,
                       env={"VISPLAN_API_KEYS": API_KEY}) as srv:
        yield srv


# ------------------------------------------------------------------------------ helpers
def wait_state(page: Page, want: str = "ready", timeout: int = TIMEOUT_MS) -> None:
    """Wait until the page is idle; fail with its status line if it went to 'error'."""
    page.wait_for_function("() => document.body.dataset.state !== 'loading'", timeout=timeout)
    state = page.evaluate("document.body.dataset.state")
    assert state == want, f"page state {state}: {page.locator('#status').inner_text()}"


def settle(page: Page) -> None:
    """Let the page lay out and draw (two animation frames)."""
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def viewer(page: Page, call: str) -> Any:
    return page.evaluate(f"() => window.visplanViewer.{call}")


def upload_and_pick(page: Page, figure9: tuple[Path, int, np.ndarray], prefix: str) -> None:
    """Upload the part with the file chooser, look from the top, click the target face's
    centroid pixel and check the page selected that face (id, area, normal shown)."""
    path, face, centroid = figure9
    page.locator("#units").select_option("mm")
    with page.expect_file_chooser() as chooser:
        page.locator("#drop").click()
    chooser.value.set_files(str(path))
    wait_state(page)
    assert "part" in viewer(page, "sceneNames()")
    assert "workspace" in viewer(page, "sceneNames()")
    part = viewer(page, "part()")
    assert part["face_count"] > 10 and part["units"] == "mm"
    # the workspace box starts as the part's default one, shown in the inputs
    ws = viewer(page, "workspace()")
    assert np.allclose(ws["min"], part["default_workspace"]["min"], rtol=1e-5)
    assert np.allclose(ws["max"], part["default_workspace"]["max"], rtol=1e-5)
    screenshot(page, f"{prefix}-part.png")

    page.locator("[data-view=top]").click()
    settle(page)
    pixel = page.evaluate("(p) => window.visplanViewer.project(p)", centroid.tolist())
    assert pixel is not None
    page.mouse.move(pixel["x"], pixel["y"])
    assert viewer(page, "hoverFace()") == face, (  # set on pointermove
        pixel, page.locator("#view canvas").bounding_box(), page.locator("#status").inner_text())
    assert "hover-face" in viewer(page, "sceneNames()")
    page.mouse.click(pixel["x"], pixel["y"])
    assert viewer(page, "targetFace()") == face
    info = page.locator("#face-info").inner_text()
    assert f"face\n{face}" in info.replace("\t", "\n") or f"face {face}" in info, info
    assert "mm²" in info and "(0, 0, 1)" in info, info
    assert "target-face" in viewer(page, "sceneNames()")
    screenshot(page, f"{prefix}-target.png")


def plan_and_check(page: Page, server: ServerProcess, face: int, prefix: str,
                   headers: dict[str, str]) -> str:
    """Submit from the page, follow the stream to success, check the scene and a viewpoint."""
    # a workspace edited by hand: the box over the enclosure of the paper's experiment
    (lo, hi) = planner.scenes.FIGURE9_WORKSPACE
    for i in range(3):
        page.locator(f"#ws-min-{i}").fill(str(lo[i]))
        page.locator(f"#ws-max-{i}").fill(str(hi[i]))
    assert viewer(page, "workspace()") == {"min": list(lo), "max": list(hi)}
    page.locator("#submit").click()
    page.wait_for_function("() => window.visplanViewer.plan() !== null", timeout=TIMEOUT_MS)
    wait_state(page)
    events = viewer(page, "events()")
    assert events and events[-1]["status"] == "succeeded" and events[-1]["final"], events
    assert events[0]["status"] in ("queued", "running"), events
    fractions = [e["progress"]["fraction"] for e in events]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0, fractions
    plan_id = viewer(page, "plan()")["id"]
    assert page.url.endswith(f"/viewer/plans/{plan_id}")
    # the plan the page submitted is the one asked for
    status = httpx.get(f"{server.url}/v1/plans/{plan_id}", headers=headers, timeout=30).json()
    assert status["request"]["target"] == {"face_id": face}
    assert status["request"]["workspace"] == {"min": list(lo), "max": list(hi)}
    assert float(page.locator("#progress").get_attribute("value") or 0) == 1.0
    check_result(page, server, plan_id, prefix, headers)
    return plan_id


def check_result(page: Page, server: ServerProcess, plan_id: str, prefix: str,
                 headers: dict[str, str]) -> None:
    names = viewer(page, "sceneNames()")
    assert "visible_region" in names and "occluded_region" in names, names
    result = httpx.get(f"{server.url}/v1/plans/{plan_id}/result", headers=headers,
                       timeout=30).json()
    vids = [v["id"] for v in result["viewpoints"]]
    assert vids and set(vids) <= set(names), (vids, names)
    rows = page.locator("#components tbody tr")
    assert rows.count() == len(result["visible_region"]["components"])
    assert "mm³" in page.locator("#volumes").inner_text()
    # the occluded region starts hidden; the toggles show it and make the part see-through
    assert page.evaluate("window.visplanViewer.isShown('visible_region')") is True
    assert page.evaluate("window.visplanViewer.isShown('occluded_region')") is False
    assert viewer(page, "partOpacity()") == 1
    page.locator("#show-occluded").check()
    page.locator("#see-through").check()
    assert page.evaluate("window.visplanViewer.isShown('occluded_region')") is True
    assert viewer(page, "partOpacity()") < 0.5
    screenshot(page, f"{prefix}-result.png")
    page.locator("#show-occluded").uncheck()
    assert page.evaluate("window.visplanViewer.isShown('occluded_region')") is False

    # click a viewpoint's frustum in the 3-D view
    vid = vids[0]
    pixel = page.evaluate("(v) => window.visplanViewer.viewpointPixel(v)", vid)
    box = page.locator("#view canvas").bounding_box()
    assert box and box["x"] < pixel["x"] < box["x"] + box["width"], (pixel, box)
    assert box["y"] < pixel["y"] < box["y"] + box["height"], (pixel, box)
    page.mouse.click(pixel["x"], pixel["y"])
    assert viewer(page, "selectedViewpoint()") == vid
    wait_state(page)
    image = viewer(page, "imageLoaded()")
    assert image["id"] == vid
    assert [image["width"], image["height"]] == [result["camera"]["width"],
                                                 result["camera"]["height"]]
    detail = page.locator("#viewpoint-detail").inner_text()
    clearance = next(v["clearance"] for v in result["viewpoints"] if v["id"] == vid)
    assert "clearance" in detail and "mm" in detail, detail
    robot = httpx.get(f"{server.url}/v1/plans/{plan_id}/robot-program?robot=crr"
                      f"&planning_scene=false", headers=headers, timeout=120).json()
    reach = next(v for v in robot["views"] if v["id"] == vid)
    assert ("reachable\nyes" in detail) == reach["reachable"], detail
    # its camera path is drawn (with a key too: the program came through fetch)
    path = viewer(page, "cameraPath()")
    assert ({"approach", "view", "retreat"} <= set(path or {})) == reach["reachable"], path
    assert f"{clearance:.4g}"[:4] in detail, (clearance, detail)
    page.locator("#vp-image").scroll_into_view_if_needed()
    screenshot(page, f"{prefix}-viewpoint.png")

    # the downloads: GLB, JSON, robot program
    for link, check in (("#dl-glb", lambda b: b[:4] == b"glTF"),
                        ("#dl-json", lambda b: json.loads(b)["plan_id"] == plan_id),
                        ("#dl-robot", lambda b: json.loads(b)["robot"] == "crr")):
        with page.expect_download(timeout=TIMEOUT_MS) as dl:
            page.locator(link).click()
        data = Path(dl.value.path()).read_bytes()
        assert check(data), (link, data[:200])


# -------------------------------------------------------------------------------- tests
def test_viewer_assets_are_local(server: ServerProcess) -> None:
    """The page and its deep link are one HTML that names only this server's files, and
    three.js is served from the package with its licence."""
    for path in ("/viewer/", "/viewer/plans/pln_x"):
        r = httpx.get(server.url + path, timeout=30)
        assert r.status_code == 200 and "text/html" in r.headers["content-type"]
        assert "http://" not in r.text and "https://" not in r.text, r.text
        assert "__VISPLAN_ROOT__" not in r.text
    assert httpx.get(server.url + "/viewer", timeout=30,
                     follow_redirects=False).headers["location"] == "/viewer/"
    for asset in ("vendor/three/build/three.module.js", "vendor/three/build/three.core.js",
                  "vendor/three/examples/jsm/loaders/GLTFLoader.js", "main.js", "scene.js"):
        r = httpx.get(f"{server.url}/viewer/static/{asset}", timeout=30)
        assert r.status_code == 200 and "javascript" in r.headers["content-type"], asset
    licence = httpx.get(f"{server.url}/viewer/static/vendor/three/LICENSE", timeout=30).text
    assert "MIT" in licence and "three.js authors" in licence


def test_upload_pick_plan_and_viewpoint(server: ServerProcess, figure9: Any,
                                        watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(server.url + "/viewer/")
    wait_state(page)
    assert page.locator("#key-section").is_hidden()
    screenshot(page, "viewer-start.png")
    upload_and_pick(page, figure9, "viewer")
    plan_and_check(page, server, figure9[1], "viewer", {})
    assert any(u.endswith("/events") for u in watch.requests), watch.requests
    assert_local_only(watch, server, "blob:")


def test_with_api_keys(keyed_server: ServerProcess, figure9: Any,
                       watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    sent: list[tuple[str, str | None]] = []
    page.on("request", lambda r: sent.append((r.url, r.headers.get("authorization")))
            if "/v1/" in r.url else None)
    page.goto(keyed_server.url + "/viewer/")
    wait_state(page)
    assert page.locator("#key-section").is_visible()
    assert page.evaluate("document.activeElement.id") == "key-input"  # focus is on the key
    screenshot(page, "viewer-keys-ask.png")
    page.locator("#key-input").fill("wrong-key")
    page.locator("#key-input").press("Enter")
    wait_state(page, "error")
    assert page.locator("#key-section").is_visible()
    assert page.evaluate("sessionStorage.getItem('visplan.apiKey')") is None
    page.locator("#key-input").fill(API_KEY)
    page.locator("#key-submit").click()
    wait_state(page)
    assert page.locator("#key-section").is_hidden()
    assert page.evaluate("sessionStorage.getItem('visplan.apiKey')") == API_KEY
    assert page.evaluate("localStorage.length") == 0  # kept for the tab only
    upload_and_pick(page, figure9, "viewer-keys")
    headers = {"Authorization": f"Bearer {API_KEY}"}
    plan_and_check(page, keyed_server, figure9[1], "viewer-keys", headers)
    events = [a for u, a in sent if u.endswith("/events")]
    assert events and all(a == f"Bearer {API_KEY}" for a in events), events
    after_key = sent[next(i for i, (u, a) in enumerate(sent) if a == f"Bearer {API_KEY}"):]
    assert all(a == f"Bearer {API_KEY}" for _, a in after_key), after_key
    # the wrong key's 401 is the one console error Chromium logs ("Failed to load
    # resource"): an answer of this server (the page learns that keys are on from
    # /openapi.json, without a refused call)
    refused = [e for e in watch.errors if "401" in e]
    assert len(refused) == 1, watch.errors
    watch.errors = [e for e in watch.errors if "401" not in e]
    assert_local_only(watch, keyed_server, "blob:")


def test_deep_link_opens_a_finished_plan(server: ServerProcess, figure9: Any,
                                         watched: tuple[Page, PageWatch]) -> None:
    path, face, _ = figure9
    with httpx.Client(base_url=server.url, timeout=60) as http:
        part = http.post("/v1/parts?filename=figure9.stl&units=mm",
                         content=path.read_bytes()).json()
        plate = trimesh.creation.box(extents=(20.0, 20.0, 4.0))
        plate.apply_translation((80.0, 80.0, 90.0))
        occluder = http.post("/v1/parts?filename=plate.stl&units=mm",
                             content=bytes(plate.export(file_type="stl"))).json()
        plan = http.post("/v1/plans", json={"part_id": part["id"], "target": {"face_id": face},
                                            "occluder_part_ids": [occluder["id"]],
                                            "viewpoints": True}).json()
        for _ in range(1200):
            if http.get(f"/v1/plans/{plan['id']}").json()["status"] in (
                    "succeeded", "failed", "canceled"):
                break
            time.sleep(0.1)
    page, watch = watched
    page.goto(f"{server.url}/viewer/plans/{plan['id']}")
    wait_state(page)
    assert viewer(page, "plan()")["status"] == "succeeded"
    assert viewer(page, "targetFace()") == face
    assert viewer(page, "occluders()") == [occluder["id"]]
    assert f"occluder-{occluder['id']}" in viewer(page, "sceneNames()")
    check_result(page, server, plan["id"], "viewer-deep-link", {})
    assert_local_only(watch, server, "blob:")


def test_unknown_plan_link_is_an_error(server: ServerProcess,
                                       watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(f"{server.url}/viewer/plans/pln_does_not_exist")
    wait_state(page, "error")
    assert "pln_does_not_exist" in page.locator("#status").inner_text()
    screenshot(page, "viewer-error.png")
    watch.errors = [e for e in watch.errors if "404" not in e]
    assert_local_only(watch, server, "blob:")


@pytest.fixture(scope="module")
def slow_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of its own whose every job waits 30 s (reporting progress) before planning:
    time to cancel it."""
    with ServerProcess(tmp_path_factory.mktemp("viewer-slow") / "data", workers=1,
                       env={"VISPLAN_DEBUG_JOB_DELAY": "30"}) as srv:
        yield srv


def test_keyboard_only_pick_and_cancel(slow_server: ServerProcess, figure9: Any,
                                       watched: tuple[Page, PageWatch]) -> None:
    """Without the mouse: Tab to the drop zone, Enter opens the file chooser, the face id is
    typed; the plan is submitted with Enter on the focused button and canceled the same
    way while the stream reports it running; the stream's last event is 'canceled'."""
    path, face, _ = figure9
    page, watch = watched
    page.goto(slow_server.url + "/viewer/")
    wait_state(page)
    page.locator("#units").select_option("mm")
    for _ in range(20):
        page.keyboard.press("Tab")
        if page.evaluate("document.activeElement.id") == "drop":
            break
    assert page.evaluate("document.activeElement.id") == "drop"
    with page.expect_file_chooser() as chooser:
        page.keyboard.press("Enter")
    chooser.value.set_files(str(path))
    wait_state(page)
    page.locator("#face-id").focus()
    page.keyboard.type(str(face))
    page.keyboard.press("Tab")  # change event
    assert viewer(page, "targetFace()") == face
    assert "target-face" in viewer(page, "sceneNames()")
    # two occluder parts (plates over the enclosure) added with the keyboard, one removed
    occluder_ids = []
    for k, corner in enumerate(((70.0, 70.0, 90.0), (-30.0, -30.0, 90.0))):
        plate = trimesh.creation.box(extents=(20.0, 20.0, 4.0))
        plate.apply_translation(corner)
        file = path.parent / f"plate{k}.stl"
        file.write_bytes(bytes(plate.export(file_type="stl")))
        page.locator("#add-occluder").focus()
        with page.expect_file_chooser() as chooser:
            page.keyboard.press("Enter")
        chooser.value.set_files(str(file))
        wait_state(page)
        occluder_ids = viewer(page, "occluders()")
        assert len(occluder_ids) == k + 1
        assert f"occluder-{occluder_ids[-1]}" in viewer(page, "sceneNames()")
    page.locator(f"[data-occluder='{occluder_ids[0]}']").focus()
    page.keyboard.press("Enter")
    assert viewer(page, "occluders()") == occluder_ids[1:]
    assert f"occluder-{occluder_ids[0]}" not in viewer(page, "sceneNames()")
    page.locator("#submit").focus()
    page.keyboard.press("Enter")
    page.wait_for_function("() => window.visplanViewer.plan()?.status === 'running'",
                           timeout=TIMEOUT_MS)
    assert page.locator("#cancel").is_enabled(), (viewer(page, "plan()"), viewer(page, "events()"),
                                                  page.locator("#status").inner_text())
    screenshot(page, "viewer-running.png")
    page.locator("#cancel").focus()
    page.keyboard.press("Enter")
    page.wait_for_function("() => window.visplanViewer.plan()?.status === 'canceled'",
                           timeout=TIMEOUT_MS)
    wait_state(page)
    events = viewer(page, "events()")
    assert events[-1]["status"] == "canceled" and events[-1]["final"], events
    assert "canceled" in page.locator("#status").inner_text()
    assert page.locator("#result-section").is_hidden()
    plan_id = viewer(page, "plan()")["id"]
    status = httpx.get(f"{slow_server.url}/v1/plans/{plan_id}", timeout=30).json()
    assert status["status"] == "canceled"
    assert status["request"]["occluder_part_ids"] == occluder_ids[1:]
    assert status["request"]["target"] == {"face_id": face}
    assert_local_only(watch, slow_server, "blob:")
