"""Issue 15, the viewer's camera path and plan settings, in headless Chromium against a real
``visplan serve`` on loopback (the fixtures and helpers of ``test_viewer_browser``).

The camera path: a clicked viewpoint's approach, view and retreat are lines in the 3-D scene
whose end points are where the robot program puts the camera, checked against the robot's
own forward kinematics of the program's joints (not the page's or the service's copy of
them), against the plan's viewpoint and against the program's approach stand-off; styles
tell them apart without colour; the toggle hides the path.

The settings: the camera and constraint fields start as the server's defaults, bad values
get a message naming the field and keep the plan from being submitted, and edited values
reach the stored plan request (and the result's camera: the image has the typed size); a
deep link shows the stored request's settings. The 3-D view is usable from the keyboard.
"""

from __future__ import annotations

import math
from typing import Any

import httpx
import numpy as np
import pytest
from playwright.sync_api import Page

from planner.viewpoints import ViewConstraints
from robot_adapter import Kinematics, load_robot
from robot_adapter.trajectory import JointTrajectory
from service.planning import build_camera, default_viewpoint_camera
from service.testing import ServerProcess
from tests.browser import PageWatch, assert_local_only, screenshot

# the fixtures (server, browser, figure9, watched) come from tests/service/conftest.py
from tests.service.test_viewer_browser import TIMEOUT_MS, settle, upload_and_pick, viewer, wait_state

pytestmark = pytest.mark.browser


def submit_and_wait(page: Page) -> str:
    page.locator("#submit").click()
    page.wait_for_function("() => window.visplanViewer.plan() !== null", timeout=TIMEOUT_MS)
    wait_state(page)
    assert viewer(page, "plan()")["status"] == "succeeded", page.locator("#status").inner_text()
    return viewer(page, "plan()")["id"]


def program_camera(prog: dict[str, Any], label: str) -> np.ndarray:
    """Where the program's joints at waypoint ``label`` put the camera, part frame and units:
    the robot adapter's forward kinematics with the program's own frames."""
    traj = JointTrajectory.from_dict(prog)
    q = traj.waypoint(label).positions
    kin = Kinematics(load_robot(prog["robot"]))
    c2o = (np.linalg.inv(np.array(prog["object2world"])) @ kin.forward(q)
           @ np.array(prog["camera2gripper"]))
    return c2o[:3, 3] / prog["metres_per_part_unit"]


def test_camera_path_of_a_clicked_viewpoint(server: ServerProcess, figure9: Any,
                                            watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(server.url + "/viewer/")
    wait_state(page)
    upload_and_pick(page, figure9, "viewer-path")
    plan_id = submit_and_wait(page)
    # nothing edited: the request leaves camera, constraints and roll to the server
    stored = httpx.get(f"{server.url}/v1/plans/{plan_id}", timeout=30).json()["request"]
    assert stored.get("camera") is None and stored.get("constraints") is None
    assert stored.get("roll") is None and stored["viewpoints"] is True
    result = httpx.get(f"{server.url}/v1/plans/{plan_id}/result", timeout=30).json()
    prog = httpx.get(f"{server.url}/v1/plans/{plan_id}/robot-program?robot=crr"
                     f"&planning_scene=false", timeout=120).json()
    reachable = [v["id"] for v in prog["views"] if v["reachable"]]
    assert reachable, prog["views"]
    assert viewer(page, "cameraPath()") is None  # nothing selected yet

    vid = reachable[0]
    vp = next(v for v in result["viewpoints"] if v["id"] == vid)
    pixel = page.evaluate("(v) => window.visplanViewer.viewpointPixel(v)", vid)
    page.mouse.click(pixel["x"], pixel["y"])
    wait_state(page)
    assert viewer(page, "selectedViewpoint()") == vid
    path = viewer(page, "cameraPath()")
    assert {"approach", "view", "retreat"} <= set(path), path
    names = viewer(page, "sceneNames()")
    for kind in ("approach", "view", "retreat"):
        assert f"camera-path-{kind}" in names, names
    bounds = viewer(page, "part()")["bounds"]
    tol = 1e-4 * float(np.linalg.norm(np.subtract(bounds["max"], bounds["min"])))  # float32 in m
    approach_at = program_camera(prog, f"approach:{vid}")
    view_at = program_camera(prog, f"view:{vid}")
    retreat_at = program_camera(prog, f"retreat:{vid}")
    a, r = np.array(path["approach"]), np.array(path["retreat"])
    assert np.allclose(a[0], approach_at, atol=tol) and np.allclose(a[-1], view_at, atol=tol), (a, approach_at, view_at)
    assert np.allclose(r[0], view_at, atol=tol) and np.allclose(r[-1], retreat_at, atol=tol), (r, view_at, retreat_at)
    # the view is the plan's viewpoint; the approach comes in along its line of sight from
    # the program's stand-off (0.05 m = 50 mm)
    assert np.allclose(view_at, vp["position"], atol=1e-6)
    axis = np.array(vp["camera2object"])[:3, 2]
    back = approach_at - view_at
    assert math.isclose(np.linalg.norm(back), 50.0, rel_tol=1e-6), back
    assert np.allclose(back / np.linalg.norm(back), -axis, atol=1e-6)
    # the view segment: from the camera along its axis to the target (its distance)
    sight = np.array(path["view"])
    assert np.allclose(sight[0], view_at, atol=tol)
    assert np.allclose(sight[1] - sight[0], vp["distance"] * axis, atol=tol * 10)
    # the transit starts where the robot was before (here the program's start)
    labels = [w["label"] for w in prog["waypoints"]]
    before = labels[labels.index(f"approach:{vid}") - 1]
    assert np.allclose(path["transit"][0], program_camera(prog, before), atol=tol)
    assert np.allclose(path["transit"][-1], approach_at, atol=tol)

    # told apart by style, not only colour: solid approach with an arrow, dashed retreat with
    # an arrow, the view's camera ball
    style = viewer(page, "cameraPathStyle()")
    assert not style["approach"]["dashed"] and style["approach"]["arrow"]
    assert style["retreat"]["dashed"] and style["retreat"]["arrow"]
    assert style["view"]["ball"] and style["transit"]["dashed"]
    assert len({style[k]["colour"] for k in ("approach", "retreat", "transit")}) == 3
    legend = page.locator("#path-legend")
    assert legend.is_visible() and legend.locator("li").count() == 4
    assert "approach" in legend.inner_text() and "retreat" in legend.inner_text()
    # the waypoint list gives the camera positions with units
    listed = page.locator("#vp-path").inner_text()
    assert "approach at" in listed and "mm" in listed, listed
    assert page.evaluate("window.visplanViewer.isShown('camera-path')") is True
    page.locator("#show-path").scroll_into_view_if_needed()
    screenshot(page, "viewer-camera-path.png")
    # the whole path brought into the view: every end point projects inside the canvas
    page.locator("#frame-path").click()
    settle(page)
    box = page.locator("#view canvas").bounding_box()
    for p in (approach_at, retreat_at, path["transit"][0]):
        px = page.evaluate("(p) => window.visplanViewer.project(p)", list(map(float, p)))
        assert px and box["x"] <= px["x"] <= box["x"] + box["width"], (p, px, box)
        assert box["y"] <= px["y"] <= box["y"] + box["height"], (p, px, box)
    page.locator("#path-legend").scroll_into_view_if_needed()
    screenshot(page, "viewer-camera-path-whole.png")
    page.locator("#show-path").uncheck()
    assert page.evaluate("window.visplanViewer.isShown('camera-path')") is False
    page.locator("#show-path").check()
    assert page.evaluate("window.visplanViewer.isShown('camera-path')") is True

    # another viewpoint (from the list, with the keyboard): its path replaces the first
    other = next((v for v in reachable if v != vid), None)
    if other is not None:
        page.locator(f"#viewpoints [data-viewpoint='{other}']").focus()
        page.keyboard.press("Enter")
        wait_state(page)
        names = viewer(page, "sceneNames()")
        assert names.count("camera-path") == 1 and names.count("camera-path-approach") == 1
        a2 = np.array(viewer(page, "cameraPath()")["approach"])
        assert np.allclose(a2[-1], program_camera(prog, f"view:{other}"), atol=tol)
    # the 3-D view takes the keyboard: Shift+arrow orbits, "-" zooms out
    canvas = page.locator("#view canvas")
    canvas.focus()
    assert page.evaluate("document.activeElement.tagName") == "CANVAS"
    before_cam = np.array(viewer(page, "viewCamera()"))
    page.keyboard.press("Shift+ArrowLeft")
    settle(page)
    orbited = np.array(viewer(page, "viewCamera()"))
    assert np.linalg.norm(orbited - before_cam) > 1e-6
    page.keyboard.press("-")
    assert np.linalg.norm(np.array(viewer(page, "viewCamera()"))) != np.linalg.norm(orbited)
    assert_local_only(watch, server)


def test_camera_and_constraint_settings(server: ServerProcess, figure9: Any,
                                        watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(server.url + "/viewer/")
    wait_state(page)
    defaults = httpx.get(f"{server.url}/viewer/defaults.json", timeout=30).json()
    cam = defaults["camera"]
    assert cam["width"] == 480 and cam["body"]["attachments"]  # the Javelin on the gripper
    # what the page starts from is the camera the server uses when none is sent
    assert build_camera(cam) == default_viewpoint_camera()
    assert defaults["constraints"] == ViewConstraints().to_dict() and defaults["roll"] == 0
    # the fields show the defaults, with their units; constraints off
    assert page.locator("#cam-width").input_value() == "480"
    assert page.locator("#cam-height").input_value() == "384"
    assert page.locator("#cam-focal").input_value() == "16"
    assert float(page.locator("#cam-pixel-x").input_value()) == pytest.approx(
        cam["pixel_size_mm"][0] * 1000, rel=1e-5)
    assert page.locator("#cam-fnum").input_value() == "5.6"
    assert page.locator("#cam-roll").input_value() == "0"
    for box in ("#con-fov", "#con-res", "#con-angle", "#con-dof"):
        assert not page.locator(box).is_checked()
    assert page.locator("#con-angle-max").is_disabled()
    labels = page.locator("#settings").inner_text()
    for unit in ("px", "mm", "µm", "°"):
        assert unit in labels, (unit, labels)
    assert "22.6° × 17.1°" in page.locator("#cam-derived").inner_text()
    upload_and_pick(page, figure9, "viewer-settings")

    # bad values: a message naming the field, the field marked, no plan
    for field, text, message in (("#cam-width", "0", "Image width (px) must be at least 1"),
                                 ("#cam-focal", "-3", "Focal length (mm) must be more than 0"),
                                 ("#cam-height", "2.5", "Image height (px) must be a whole number"),
                                 ("#cam-roll", "", "camera roll (°) is empty")):
        good = page.locator(field).input_value()
        page.locator(field).fill(text)
        assert message in page.locator(f"{field}-error").inner_text(), message
        assert page.locator(field).get_attribute("aria-invalid") == "true"
        assert message in page.locator("#settings-error").inner_text()
        assert page.locator("#submit").is_disabled()
        page.locator(field).fill(good)
        assert page.locator(f"{field}-error").inner_text() == ""
        assert page.locator("#submit").is_enabled()
    page.locator("#con-angle").check()
    assert page.locator("#con-angle-max").is_enabled()
    page.locator("#con-angle-max").fill("120")
    assert "at most 90" in page.locator("#con-angle-max-error").inner_text()
    assert page.locator("#submit").is_disabled()
    screenshot(page, "viewer-settings-error.png")

    # edited settings, by keyboard where it matters: Tab from the viewpoints box reaches them
    page.locator("#want-viewpoints").focus()
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "cam-width"
    page.keyboard.press("Control+A")
    page.keyboard.type("320")
    page.locator("#cam-height").fill("256")
    page.locator("#cam-focal").fill("12")
    page.locator("#cam-focus").fill("200")
    page.locator("#cam-roll").fill("30")
    page.locator("#con-angle-max").fill("70")
    page.locator("#con-dof").check()
    assert "px" in page.locator("#cam-derived").inner_text()
    plan_id = submit_and_wait(page)
    req = httpx.get(f"{server.url}/v1/plans/{plan_id}", timeout=30).json()["request"]
    assert req["camera"]["width"] == 320 and req["camera"]["height"] == 256
    assert req["camera"]["focal_length_mm"] == 12 and req["camera"]["focus_distance_mm"] == 200
    # the fields not edited keep the default's exact values (not their rounded display)
    assert req["camera"]["pixel_size_mm"] == cam["pixel_size_mm"]
    assert req["camera"]["f_number"] == cam["f_number"] and req["camera"]["coc_mm"] == cam["coc_mm"]
    assert req["camera"]["body"] == cam["body"]
    assert req["camera"]["name"] == "javelin-480x384 (edited)"  # not the Javelin any more
    assert req["constraints"]["max_angle_deg"] == 70 and req["constraints"]["depth_of_field"] is True
    assert req["constraints"]["fov_margin_px"] is None and req["constraints"]["min_px_per_unit"] is None
    assert req["roll"] == pytest.approx(math.radians(30))
    assert viewer(page, "planRequest()")["camera"]["width"] == 320
    # the result was planned with that camera: its images have the typed size
    result = httpx.get(f"{server.url}/v1/plans/{plan_id}/result", timeout=30).json()
    assert result["camera"]["width"] == 320 and result["camera"]["focal_length_mm"] == 12
    assert "12 mm lens" in page.locator("#volumes").inner_text()
    vids = [v["id"] for v in result["viewpoints"]]
    assert vids, result["viewpoints_infeasible"]
    page.locator(f"#viewpoints [data-viewpoint='{vids[0]}']").click()
    wait_state(page)
    assert viewer(page, "imageLoaded()")["width"] == 320
    assert viewer(page, "imageLoaded()")["height"] == 256

    # the deep link shows the stored request's settings
    page.goto(f"{server.url}/viewer/plans/{plan_id}")
    wait_state(page)
    assert page.locator("#cam-width").input_value() == "320"
    assert page.locator("#cam-focal").input_value() == "12"
    assert page.locator("#con-angle").is_checked() and page.locator("#con-angle-max").input_value() == "70"
    assert page.locator("#con-dof").is_checked() and not page.locator("#con-fov").is_checked()
    assert float(page.locator("#cam-roll").input_value()) == pytest.approx(30)
    # reset: the defaults again, sent as no camera at all
    page.locator("#settings-reset").click()
    assert page.locator("#cam-width").input_value() == "480"
    s = viewer(page, "settings()")
    assert s["camera"] is None and s["constraints"] is None and s["roll"] is None and not s["errors"]
    # a plan whose camera came through the API as a matrix: said so, the fields show the
    # default camera, nothing is wrong with them
    part_id = viewer(page, "part()")["id"]
    matrix = {"width": 480, "height": 384,
              "camera_matrix": [[1200.0, 0.0, 239.5], [0.0, 1280.0, 191.5], [0.0, 0.0, 1.0]]}
    with httpx.Client(base_url=server.url, timeout=60) as http:
        other = http.post("/v1/plans", json={"part_id": part_id, "target": {"face_id": figure9[1]},
                                             "camera": matrix, "viewpoints": True}).json()
    page.goto(f"{server.url}/viewer/plans/{other['id']}")
    wait_state(page)
    assert "camera matrix" in page.locator("#camera-note").inner_text()
    assert page.locator("#cam-focal").input_value() == "16"
    assert viewer(page, "settings()")["errors"] == [] and page.locator("#submit").is_enabled()
    # without viewpoints the settings do not apply (disabled, not checked)
    page.locator("#want-viewpoints").uncheck()
    assert page.locator("#cam-width").is_disabled()
    page.locator("#want-viewpoints").check()
    assert page.locator("#cam-width").is_enabled()
    assert_local_only(watch, server)


def test_drop_a_file_edit_and_fit_the_workspace(server: ServerProcess, figure9: Any,
                                                watched: tuple[Page, PageWatch]) -> None:
    """A file dropped on the drop zone is uploaded; a workspace with min above max is refused
    with a message (and no plan), "Fit to part" puts the part's default box back; a plan with
    constraints that some components cannot meet lists why, per component."""
    path, face, _ = figure9
    page, watch = watched
    page.goto(server.url + "/viewer/")
    wait_state(page)
    page.locator("#units").select_option("mm")
    page.evaluate("""(bytes) => {
        const dt = new DataTransfer();
        dt.items.add(new File([new Uint8Array(bytes)], "dropped-figure9.stl"));
        const drop = document.querySelector("#drop");
        drop.dispatchEvent(new DragEvent("dragover", {dataTransfer: dt, bubbles: true, cancelable: true}));
        window.__overDuringDrag = drop.classList.contains("over");
        drop.dispatchEvent(new DragEvent("drop", {dataTransfer: dt, bubbles: true, cancelable: true}));
    }""", list(path.read_bytes()))
    assert page.evaluate("window.__overDuringDrag") is True
    wait_state(page)
    part = viewer(page, "part()")
    # the dropped file went up (a server that has these bytes already answers with that part)
    assert any("/v1/parts?filename=dropped-figure9.stl" in u for u in watch.requests), watch.requests
    assert part["units"] == "mm" and part["face_count"] > 10
    assert "part" in viewer(page, "sceneNames()")
    assert "(mm)" in page.locator("#ws-title").inner_text()
    page.locator("#face-id").fill(str(face))
    page.locator("#face-id").press("Tab")
    assert viewer(page, "targetFace()") == face and page.locator("#submit").is_enabled()
    # with the keyboard, the arrows step through the faces, each highlighted as the target
    page.locator("#face-id").press("ArrowUp")
    assert viewer(page, "targetFace()") == face + 1
    assert f"face\n{face + 1}" in page.locator("#face-info").inner_text().replace("\t", "\n")
    page.locator("#face-id").press("ArrowDown")
    assert viewer(page, "targetFace()") == face
    # min above max along z: refused, with the axis named; no box in the scene
    page.locator("#ws-min-2").fill("1000")
    assert "(z)" in page.locator("#ws-error").inner_text()
    assert page.locator("#submit").is_disabled()
    assert "workspace" not in viewer(page, "sceneNames()")
    page.locator("#ws-fit").click()
    ws = viewer(page, "workspace()")
    assert np.allclose(ws["min"], part["default_workspace"]["min"], rtol=1e-5)
    assert np.allclose(ws["max"], part["default_workspace"]["max"], rtol=1e-5)
    assert page.locator("#ws-error").inner_text() == "" and page.locator("#submit").is_enabled()
    assert "workspace" in viewer(page, "sceneNames()")
    # constraints no sampled viewpoint of the small component meets: said per component
    page.locator("#con-dof").check()
    page.locator("#con-res").check()
    page.locator("#con-res-min").fill("8")
    plan_id = submit_and_wait(page)
    result = httpx.get(f"{server.url}/v1/plans/{plan_id}/result", timeout=30).json()
    infeasible = result["viewpoints_infeasible"]
    assert infeasible, result["viewpoints"]
    listed = page.locator("#infeasible li")
    assert listed.count() == len(infeasible)
    text = page.locator("#infeasible").inner_text()
    for i in infeasible:
        assert i["message"] in text, (i, text)
    assert f"{len(infeasible)} infeasible" in page.locator("#viewpoint-note").inner_text()
    assert_local_only(watch, server)
