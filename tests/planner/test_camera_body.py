"""Issue 16 item 3, the planner half: the camera's physical body (box and lens, and solids
attached to it) in ``planner.camera``, and viewpoints whose body would meet the part are not
offered (``planner.viewpoints``).

The body checks of the planner (python-fcl) are checked here by independent means: dense
samples of the body's volume tested with trimesh's ``contains`` on the part, and the
distances of dense samples of its surface to the part (``trimesh.proximity``)."""

from __future__ import annotations

import math

import manifold3d
import numpy as np
import pytest
import trimesh

import planner
from planner import scenes
from planner.camera import DEFAULT_CAMERA_BODY, BodySolid, Camera, CameraBody, CameraError, look_at
from planner.part import load_part
from planner.target import Target
from planner.viewpoints import BodyCheck, plan_viewpoints
from planner.workspace import Workspace


# ---------------------------------------------------------------------------- helpers
def body_samples(body: CameraBody, camera2object: np.ndarray, units_per_metre: float,
                 n: int = 14, surface: bool = False) -> np.ndarray:
    """Points of the body's box and lens (and attachments), in the part frame (part units):
    a regular ``n``-grid through the volume, or (``surface``) on the boundary only."""
    pts = []
    g = np.linspace(-0.5, 0.5, n)
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    unit = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    if surface:
        unit = unit[np.abs(unit).max(axis=1) >= 0.5 - 1e-12]
    solids = [("box", body.body_size, body.box_origin()),
              ("cylinder", (body.lens_radius, body.lens_length), body.lens_origin())]
    solids += [(a.shape, a.dims, np.asarray(a.origin)) for a in body.attachments]
    for shape, dims, origin in solids:
        if shape == "box":
            local = unit * np.asarray(dims)
        else:
            r, length = dims
            # the disc as a polar grid (on its rim only for the surface), the axis along z
            rr = np.linspace(0.0, 1.0, n) if not surface else np.array([1.0])
            aa = np.linspace(0.0, 2 * np.pi, 4 * n, endpoint=False)
            zz = np.linspace(-0.5, 0.5, n)
            R_, A_, Z_ = np.meshgrid(rr, aa, zz, indexing="ij")
            local = np.column_stack([r * (R_ * np.cos(A_)).ravel(), r * (R_ * np.sin(A_)).ravel(),
                                     length * Z_.ravel()])
            if surface:  # and the two end discs
                rd, ad = np.meshgrid(np.linspace(0, 1, n), aa, indexing="ij")
                disc = np.column_stack([r * (rd * np.cos(ad)).ravel(), r * (rd * np.sin(ad)).ravel()])
                local = np.vstack([local] + [np.column_stack([disc, np.full(len(disc), z * length)])
                                             for z in (-0.5, 0.5)])
        p = local @ origin[:3, :3].T + origin[:3, 3]
        pts.append(p)
    P = np.vstack(pts) * units_per_metre
    T = np.asarray(camera2object)
    return P @ T[:3, :3].T + T[:3, 3]


def samples_inside(mesh: trimesh.Trimesh, pts: np.ndarray) -> int:
    return int(np.count_nonzero(mesh.contains(pts)))


def surface_distance(mesh: trimesh.Trimesh, pts: np.ndarray) -> float:
    """Smallest distance (part units) of the points to the mesh surface (trimesh)."""
    _, d, _ = trimesh.proximity.closest_point(mesh, pts)
    return float(np.min(d))


def pocket_scene(width: float, target: tuple[float, float], top: float) -> tuple:
    """A 120 x 120 x 100 mm block with a square pocket ``width`` wide down to z = 20 (80 mm
    deep), the target a square ``target = (lo, hi)`` in x and y on the pocket floor, and the
    workspace the block's footprint from z = 25 up to ``top``."""
    blk = manifold3d.Manifold.cube([120.0, 120.0, 100.0])
    a = 60.0 - width / 2.0
    pocket = manifold3d.Manifold.cube([width, width, 90.0]).translate([a, a, 20.0])
    m = (blk - pocket).to_mesh64()
    mesh = trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64),
                           process=False)
    part = load_part(mesh, units="mm", name=f"pocket{width:g}")
    t0, t1 = target
    tgt = Target.from_polygon(np.array([[t0, t0, 20], [t1, t0, 20], [t1, t1, 20], [t0, t1, 20]], float))
    ws = Workspace(np.array([0.0, 0.0, 25.0]), np.array([120.0, 120.0, top]))
    return part, planner.plan_visibility(part, tgt, workspace=ws)


@pytest.fixture(scope="module")
def fig9() -> tuple:
    part, target, ws = scenes.figure9()
    return part, target, planner.plan_visibility(part, target, workspace=ws)


# ---------------------------------------------------------------------------- the model
def test_body_round_trips_and_is_validated() -> None:
    jaw = BodySolid("jaw", "box", (0.01, 0.03, 0.05), look_at(np.array([0.02, 0.0, 0.0]), np.zeros(3)))
    rod = BodySolid("rod", "cylinder", (0.005, 0.1), np.eye(4))
    for cam in (Camera.javelin(), Camera.javelin(body=None),
                Camera.javelin(body=DEFAULT_CAMERA_BODY.with_attachments([jaw, rod])),
                Camera.from_matrix(640, 480, [[800, 0, 320], [0, 800, 240], [0, 0, 1]],
                                   body={"body_size": [0.03, 0.03, 0.04], "lens_radius": 0.01,
                                         "lens_length": 0.02})):
        d = cam.to_dict()
        back = Camera.from_dict(d)
        assert back == cam and back.body == cam.body and back.to_dict() == d
        import json

        assert Camera.from_dict(json.loads(json.dumps(d))) == cam
    assert Camera.javelin().body == DEFAULT_CAMERA_BODY
    assert Camera.javelin(body=None) != Camera.javelin()
    d = Camera.javelin().to_dict()
    del d["body"]
    assert Camera.from_dict(d).body is None  # left out: no body
    for bad in ({"body_size": [0.05, 0.04], "lens_radius": 0.01, "lens_length": 0.02},
                {"body_size": [0.05, 0.04, -1], "lens_radius": 0.01, "lens_length": 0.02},
                {"body_size": [0.05, 0.04, 0.03], "lens_radius": 0.0, "lens_length": 0.02},
                {"body_size": [0.05, 0.04, 0.03], "lens_radius": 0.01},
                {"body_size": [0.05, 0.04, 0.03], "lens_radius": 0.01, "lens_length": 0.02, "x": 1},
                {"body_size": [0.05, 0.04, 0.03], "lens_radius": 0.01, "lens_length": 0.02,
                 "attachments": [{"name": "a", "shape": "sphere", "dims": [1], "origin": np.eye(4).tolist()}]},
                {"body_size": [0.05, 0.04, 0.03], "lens_radius": 0.01, "lens_length": 0.02,
                 "attachments": [{"name": "a", "shape": "box", "dims": [1, 1, 1],
                                  "origin": (2 * np.eye(4)).tolist()}]}):
        with pytest.raises(CameraError):
            Camera.from_dict({**Camera.javelin().to_dict(), "body": bad})


def test_body_geometry_in_the_camera_frame() -> None:
    b = DEFAULT_CAMERA_BODY
    # the lens ends at the optical centre, the box is behind it
    assert b.lens_origin()[2, 3] + b.lens_length / 2 == pytest.approx(0.0, abs=1e-15)
    assert b.box_origin()[2, 3] + b.body_size[2] / 2 == pytest.approx(-b.lens_length, abs=1e-15)
    assert b.depth == pytest.approx(b.lens_length + b.body_size[2])
    assert b.roll_radius == pytest.approx(math.hypot(0.025, 0.0225))


def test_one_truth_with_the_robot_description() -> None:
    """The robot side's camera solids are the planner's built-in body: same sizes and poses."""
    from robot_adapter.description import load_robot
    from robot_adapter.solids import DEFAULT_CAMERA_BODY as ROBOT_DEFAULT
    from robot_adapter.solids import camera_solids

    assert ROBOT_DEFAULT == DEFAULT_CAMERA_BODY.to_dict()
    box, lens = camera_solids(load_robot("crr"))
    b = Camera.javelin().body
    assert b is not None
    assert box.shape == "box" and np.allclose(box.dims, b.body_size, rtol=0, atol=1e-15)
    assert np.allclose(box.origin, b.box_origin(), rtol=0, atol=1e-15)
    assert lens.shape == "cylinder" and np.allclose(lens.dims, (b.lens_radius, b.lens_length), rtol=0, atol=1e-15)
    assert np.allclose(lens.origin, b.lens_origin(), rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------- the distance
def test_body_distance_agrees_with_dense_samples(fig9: tuple) -> None:
    """fcl's distance is a lower bound of the sampled surface distance and within the sample
    spacing of it; where the body overlaps the part, samples of its volume are inside."""
    part, target, plan = fig9
    chk = BodyCheck(plan, DEFAULT_CAMERA_BODY, 1e-3)
    rng = np.random.default_rng(3)
    c = target.centroid
    seen_clear = seen_hit = 0
    # eyes just over the top plate (the lens, tilted, dips into it) and higher up
    eyes = [[90, 90, 61], [10, 10, 61], [50, 40, 61], [0, 0, 61], [90, 10, 64]]
    eyes += [[rng.uniform(5, 95), rng.uniform(5, 95), rng.uniform(60.5, 90)] for _ in range(5)]
    for eye in np.array(eyes, dtype=np.float64):
        T = look_at(eye, c, roll=float(rng.uniform(0, 2 * np.pi)))
        d, what = chk.distance(T)
        assert what is not None and what.endswith("@part")
        if d > 0:
            seen_clear += 1
            sd = surface_distance(part.mesh, body_samples(DEFAULT_CAMERA_BODY, T, 1e3, n=28, surface=True))
            assert d <= sd + 1e-9
            assert sd - d < 2.0  # mm: half a cell diagonal of the surface samples
            assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, T, 1e3)) == 0
        else:
            seen_hit += 1
            # a body meeting the plate: some of its volume samples are inside the part, or its
            # surface samples straddle it (a thin wall between two samples)
            vol = body_samples(DEFAULT_CAMERA_BODY, T, 1e3, n=20)
            assert samples_inside(part.mesh, vol) > 0 or surface_distance(part.mesh, vol) < 2.0
    assert seen_clear and seen_hit


def test_a_body_wholly_inside_the_part_meets_it() -> None:
    """An fcl mesh is a surface: a body wholly inside a solid touches no triangle, and must
    still read as meeting it."""
    from types import SimpleNamespace

    part = load_part(trimesh.creation.box(extents=(1000.0, 1000.0, 1000.0)), units="mm", name="big")
    chk = BodyCheck(SimpleNamespace(part=part, occluders=[]), DEFAULT_CAMERA_BODY, 1e-3)  # type: ignore[arg-type]
    T = look_at(np.zeros(3), np.array([0.0, 0.0, 100.0]))
    assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, T, 1e3)) > 0
    assert chk.distance(T)[0] == 0.0
    # looking down at the top face from 200 mm: the lens and box are behind (above) the eye
    T_out = look_at(np.array([0.0, 0.0, 700.0]), np.array([0.0, 0.0, 500.0]))
    assert chk.distance(T_out)[0] == pytest.approx(200.0, abs=1e-6)
    # metres: the same pose in a part declared in metres
    part_m = load_part(trimesh.creation.box(extents=(1.0, 1.0, 1.0)), units="m", name="big-m")
    chk_m = BodyCheck(SimpleNamespace(part=part_m, occluders=[]), DEFAULT_CAMERA_BODY, 1.0)  # type: ignore[arg-type]
    assert chk_m.distance(look_at(np.array([0.0, 0.0, 0.7]), np.array([0.0, 0.0, 0.5])))[0] == pytest.approx(0.2, abs=1e-9)


# ---------------------------------------------------------------------------- the viewpoints
def test_pocket_comfortable_view_moves_until_the_body_is_clear() -> None:
    """A 64 mm pocket, 80 mm deep, a 12 mm target in a corner of its floor and the workspace
    10 mm above its mouth: the old search (no body) puts the camera in the pocket, its body in
    the wall; the new comfortable view keeps the body clear, and the critical views (on the
    pocket walls) are reported infeasible for the body."""
    part, plan = pocket_scene(64.0, (32.0, 44.0), 110.0)
    old = plan_viewpoints(plan, Camera.javelin(body=None), seed=0)
    new = plan_viewpoints(plan, Camera.javelin(), seed=0)
    old_c, old_k = old.by_id("c0-comfortable"), old.by_id("c0-critical")
    for v in (old_c, old_k):
        assert v.body_clearance is None
        assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, v.camera2object, 1e3)) > 0, v.id
    comf = new.by_id("c0-comfortable")
    assert plan.contains(comf.position[None])[0]
    assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, comf.camera2object, 1e3)) == 0
    sd = surface_distance(part.mesh, body_samples(DEFAULT_CAMERA_BODY, comf.camera2object, 1e3, n=28, surface=True))
    assert comf.body_clearance is not None and 0 < comf.body_clearance <= sd + 1e-9 and sd - comf.body_clearance < 2.0
    # the clearance is the smaller of the region's and the body's, and the body limits it here
    region = float(trimesh.proximity.closest_point(plan.components[0].mesh, comf.position[None])[1][0])
    assert comf.clearance == pytest.approx(min(region, comf.body_clearance), abs=1e-9)
    assert "camera_body" in comf.bounded_by
    assert comf.clearance < old_c.clearance
    with pytest.raises(KeyError):
        new.by_id("c0-critical")
    (inf,) = new.infeasible
    assert inf.kind == "critical" and "camera_body" in inf.conflicts[0] and "camera body" in inf.message


def test_narrow_pocket_lens_inside_body_above() -> None:
    """A 40 mm pocket (narrower than the 50 x 45 mm body box): the new comfortable view has
    only the lens (28 mm across) in the pocket, the box above the block."""
    part, plan = pocket_scene(40.0, (50.0, 70.0), 100.0)
    old = plan_viewpoints(plan, Camera.javelin(body=None), seed=0)
    assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, old[0].camera2object, 1e3)) > 0
    new = plan_viewpoints(plan, Camera.javelin(), seed=0)
    v = new.by_id("c0-comfortable")
    T = v.camera2object
    assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, T, 1e3)) == 0
    b = DEFAULT_CAMERA_BODY
    box_bottom = T[:3, 3] - T[:3, 2] * b.lens_length * 1e3  # the box starts there, along -z
    assert v.position[2] < 100.0 - 10.0 and box_bottom[2] > 100.0 - 1.0


def test_no_body_clear_point_is_reported() -> None:
    """The same pocket with the workspace ending 32 mm below its mouth: the box cannot leave
    the pocket, so nothing is offered and both kinds are infeasible for the body."""
    part, plan = pocket_scene(40.0, (50.0, 70.0), 68.0)
    assert len(plan_viewpoints(plan, Camera.javelin(body=None), seed=0)) == 2
    vps = plan_viewpoints(plan, Camera.javelin(), seed=0)
    assert len(vps) == 0
    assert [i.kind for i in vps.infeasible] == ["comfortable", "critical"]
    assert vps.infeasible[0].conflicts == [["region", "camera_body"]]
    assert vps.infeasible[0].satisfiable_alone == {"camera_body": False}


def test_body_margin_and_any_roll() -> None:
    """``body_margin`` (m) is kept; with ``body_any_roll`` the posed body is clear at every roll."""
    part, plan = pocket_scene(64.0, (32.0, 44.0), 110.0)
    v = plan_viewpoints(plan, Camera.javelin(), seed=0, body_margin=0.005)[0]
    assert v.body_clearance is not None and v.body_clearance >= 5.0
    w = plan_viewpoints(plan, Camera.javelin(), seed=0, body_any_roll=True)[0]
    chk = BodyCheck(plan, DEFAULT_CAMERA_BODY, 1e-3)
    c = plan.target.centroid
    rolls = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    assert min(chk.distance(look_at(w.position, c, roll=r))[0] for r in rolls) >= w.body_clearance - 1e-9 > 0


def test_units_scale_the_body() -> None:
    """The body is metres, the part its own units: the same pocket declared in metres gets
    the body at 1e-3 of the size (distances scale exactly), and its comfortable view keeps
    the body clear, checked by samples in metres."""
    part, plan = pocket_scene(40.0, (50.0, 70.0), 100.0)
    mm = plan_viewpoints(plan, Camera.javelin(), seed=0)[0]
    part_m = load_part(part.mesh.copy().apply_scale(1e-3), units="m", name="pocket-m")
    ws = Workspace(plan.workspace.lo * 1e-3, plan.workspace.hi * 1e-3)
    plan_m = planner.plan_visibility(part_m, Target.from_polygon(plan.target.polygon * 1e-3), workspace=ws)
    chk_mm = BodyCheck(plan, DEFAULT_CAMERA_BODY, 1e-3)
    chk_m = BodyCheck(plan_m, DEFAULT_CAMERA_BODY, 1.0)
    T = np.array(mm.camera2object)
    T[:3, 3] *= 1e-3
    # fcl's GJK stops about 1e-6 of the model's units short (BodyCheck's docstring): 1e-6 m
    # in the metre model, 1e-6 mm in the other, so they agree to 1e-3 + 1e-6 mm (at an earlier
    # comfortable view they agreed to 3e-7 mm, at this one to 1.8e-5 mm)
    assert chk_m.distance(T)[0] * 1e3 == pytest.approx(chk_mm.distance(mm.camera2object)[0], abs=1e-3 + 1e-6)
    m = plan_viewpoints(plan_m, Camera.javelin(), seed=0).by_id("c0-comfortable")
    assert m.body_clearance is not None and m.body_clearance > 0
    assert samples_inside(part_m.mesh, body_samples(DEFAULT_CAMERA_BODY, m.camera2object, 1.0)) == 0
    assert mm.body_clearance is not None
    # the same optimum, up to the sampling search's resolution
    assert abs(m.body_clearance * 1e3 - mm.body_clearance) < 0.05 * mm.body_clearance


def test_figure9_clear_views_unchanged_and_small_hole_moved(fig9: tuple) -> None:
    part, target, plan = fig9
    old = plan_viewpoints(plan, Camera.javelin(body=None), seed=0)
    new = plan_viewpoints(plan, Camera.javelin(), seed=0)
    chk = BodyCheck(plan, DEFAULT_CAMERA_BODY, 1e-3)
    for vo in old:
        vn = new.by_id(vo.id)
        clear_before = chk.distance(vo.camera2object)[0] > 0
        if clear_before:  # the large hole's views: the body was far from the part
            assert np.array_equal(vn.position, vo.position) and np.array_equal(vn.camera2object, vo.camera2object)
            assert vn.clearance == vo.clearance or vn.clearance == pytest.approx(min(vo.clearance, vn.body_clearance))
        else:  # the small hole's: the lens met the top plate; now it clears it
            assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, vo.camera2object, 1e3)) > 0 \
                or surface_distance(part.mesh, body_samples(DEFAULT_CAMERA_BODY, vo.camera2object, 1e3,
                                                              n=28, surface=True)) < 0.5
            assert vn.body_clearance is not None and vn.body_clearance > 0
            assert samples_inside(part.mesh, body_samples(DEFAULT_CAMERA_BODY, vn.camera2object, 1e3)) == 0
    assert sum(chk.distance(v.camera2object)[0] > 0 for v in old) == 2  # c0 clear, c1 not


def test_service_figure9_robot_views_are_collision_free(fig9: tuple) -> None:
    """The service's Figure-9 plan with viewpoints (default camera: the Javelin on the default
    cell's gripper) gives a robot program whose every view is reachable without collision;
    the old viewpoints (no body) had views whose gripper or camera met the part."""
    from service.planning import compute_viewpoints, default_viewpoint_camera
    from service.robotics import robot_program

    part, target, plan = fig9
    camera, vps = compute_viewpoints(plan, {"viewpoints": True}, part)
    assert camera == default_viewpoint_camera() and camera.body.attachments
    assert Camera.from_dict(camera.to_dict()) == camera
    assert len(vps) >= 2
    prog = robot_program("crr", [v.to_dict() for v in vps], "mm", None, None, part_mesh=part.mesh)
    assert [v["id"] for v in prog["views"]] == [v.id for v in vps]
    assert all(v["reachable"] and v["clearance"] >= prog["collision"]["margin"] for v in prog["views"]), prog["views"]
    # the small hole's views are not offered, for the body and what it carries
    assert {(i.component, i.kind) for i in vps.infeasible} == {(1, "comfortable"), (1, "critical")}
    assert all("camera_body" in i.conflicts[0] for i in vps.infeasible)
    old = plan_viewpoints(plan, Camera.javelin(body=None), {"unit_mm": 1.0}, seed=0)
    prog_old = robot_program("crr", [v.to_dict() for v in old], "mm", None, None, part_mesh=part.mesh)
    bad = [v for v in prog_old["views"] if not v["reachable"]]
    assert bad and all(v["error"]["kind"] == "collision" for v in bad)


def test_tool_attachments_agree_with_the_robot_side(fig9: tuple) -> None:
    """The gripper solids the planner carries in the camera frame are where the robot's own
    collision model has them: at views solved by the robot's IK, the planner's distance of
    camera, lens and tool equals the robot checker's for the camera and is at most the
    robot's for the tool (the planner sweeps the jaw over the whole stroke)."""
    from types import SimpleNamespace

    from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER
    from robot_adapter.collision import CollisionChecker
    from robot_adapter.description import load_robot
    from robot_adapter.kinematics import Kinematics
    from robot_adapter.solids import camera_body_on
    from robot_adapter.transforms import scale_translation
    from service.robotics import defaults

    part, target, plan = fig9
    robot = load_robot("crr")
    kin = Kinematics(robot)
    o2w = np.asarray(defaults()["object2world"], float)
    body = camera_body_on(robot, DEFAULT_CAMERA2GRIPPER)
    names = {a.name.split("/")[1] for a in body.attachments}
    assert names == {"roll_link", "flange_disc", "housing", "guide_rail", "fixed_jaw", "moving_jaw"}
    only_cam = BodyCheck(SimpleNamespace(part=part, occluders=[]), CameraBody(  # type: ignore[arg-type]
        body.body_size, body.lens_radius, body.lens_length), 1e-3)
    tool_links = [robot.arm[5].child, robot.flange_link, robot.gripper_body_link, robot.gripper.child]
    c = target.centroid
    checked = 0
    for eye in ([70.0, -20.0, 200.0], [50.0, 40.0, 110.0], [95.0, 60.0, 90.0], [20.0, 20.0, 130.0]):
        T_mm = look_at(np.array(eye), c)
        sol = kin.solve_view(scale_translation(T_mm, 1e-3), o2w, DEFAULT_CAMERA2GRIPPER, seed=robot.home)
        # the camera pose the robot's joints give (forward kinematics), in the part frame, mm
        c2w = kin.forward_chain(sol.joints)[robot.tcp_link] @ DEFAULT_CAMERA2GRIPPER
        T = scale_translation(np.linalg.inv(o2w) @ c2w, 1e3)
        cam_chk = CollisionChecker.for_part(kin, part.mesh, o2w, 1e-3, DEFAULT_CAMERA2GRIPPER, links=["camera"])
        tool_chk = CollisionChecker.for_part(kin, part.mesh, o2w, 1e-3, DEFAULT_CAMERA2GRIPPER, links=tool_links)
        d_cam = float(cam_chk.distances(sol.joints).min())
        d_tool = float(tool_chk.distances(sol.joints).min())
        # fcl's GJK stops about 1e-6 of its model's units short: the robot side works in metres
        assert only_cam.distance(T)[0] * 1e-3 == pytest.approx(max(d_cam, 0.0), abs=2e-6)
        planner_all = BodyCheck(SimpleNamespace(part=part, occluders=[]), body, 1e-3).distance(T)[0] * 1e-3  # type: ignore[arg-type]
        assert planner_all <= min(max(d_cam, 0.0), max(d_tool, 0.0)) + 2e-6
        # the jaw is swept over at most its 80 mm stroke: the planner is at most that much more cautious
        assert planner_all >= min(max(d_cam, 0.0), max(d_tool, 0.0)) - 0.081
        checked += 1
    assert checked == 4
