"""Windows of a separating face (``planner.windows``): the chimneys of straight, chamfered
and counterbored holes, which occluders a window can reach, and window plans checked
against the plain union of convex pieces (which never uses windows) and the independent
oracle (``tests/oracle.py``), on built scenes and on the real plates."""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest
import trimesh
from shapely.geometry import Polygon

import planner
from planner import region, scenes, windows
from planner.convex import box_halfspaces, polytope_vertices
from planner.polygon import plane_frame
from tests import MESH_DIR
from tests.planner.helpers import manifold_mesh, oracle_sees, prism


def _ngon(cx: float, cy: float, r: float, sides: int) -> np.ndarray:
    a = np.arange(sides) * 2 * np.pi / sides + np.pi / sides
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


#: hole centres of :func:`holed_plate`: straight, chamfered on top, counterbored from the top
STRAIGHT, CHAMFERED, COUNTERBORED = (-3.0, 0.0), (0.0, 0.0), (3.0, 0.0)


def holed_plate() -> trimesh.Trimesh:
    """A plate (x, y in -6..6, z 2..3) with three 8-gon holes of circumradius 0.6: a
    straight one, one chamfered (0.2 deep, to radius 0.8 at the top), one counterbored
    (radius 1.0, 0.4 deep from the top)."""
    plate = prism(np.array([(-6, -6), (6, -6), (6, 6), (-6, 6)], float), 2.0, 3.0)
    cut = [prism(_ngon(*STRAIGHT, 0.6, 8), 1.0, 4.0), prism(_ngon(*CHAMFERED, 0.6, 8), 1.0, 4.0),
           prism(_ngon(*CHAMFERED, 0.6, 8), 2.8, 3.0, scale_top=0.8 / 0.6, centre=CHAMFERED),
           prism(_ngon(*COUNTERBORED, 0.6, 8), 1.0, 4.0), prism(_ngon(*COUNTERBORED, 1.0, 8), 2.6, 4.0)]
    return manifold_mesh(plate - manifold3d.Manifold.batch_boolean(cut, manifold3d.OpType.Add))


def _square_target(cx: float, cy: float, h: float, z: float = 0.0) -> planner.Target:
    return planner.Target.from_polygon([[cx - h, cy - h, z], [cx + h, cy - h, z], [cx + h, cy + h, z],
                                        [cx - h, cy + h, z]])


def _separator(part: planner.Part, target: planner.Target, ws: planner.Workspace):
    tol = 1e-9 * ws.diagonal
    front = np.vstack([box_halfspaces(ws.lo, ws.hi), np.concatenate([-target.normal, [-target.offset]])])
    fv = polytope_vertices(front, tol)
    bottom = max((f for f in part.faces if f.normal[2] < -0.999), key=lambda f: f.area)
    sep = windows.separator(plane_frame(bottom.normal, bottom.centroid), np.vstack(target.pieces), fv, tol)
    return bottom, sep, float(sep.heights(fv).min()) if sep is not None else None, tol


def _hole_loop(face: planner.Face, centre: tuple[float, float]) -> np.ndarray:
    return min(face.loops[1:], key=lambda lp: np.linalg.norm(lp[:, :2].mean(axis=0) - centre))


def test_separator_needs_the_target_and_the_workspace_on_opposite_sides() -> None:
    part = planner.load_part(holed_plate())
    target = _square_target(0.0, 0.0, 0.2)
    _, sep, _, _ = _separator(part, target, planner.Workspace([-6, -6, 3], [6, 6, 9]))
    assert sep is not None and sep.up @ [0, 0, 1] == pytest.approx(1.0)
    # a workspace that reaches below the plate's bottom: no separator
    _, sep, _, _ = _separator(part, target, planner.Workspace([-6, -6, 1.5], [6, 6, 9]))
    assert sep is None


@pytest.mark.parametrize("centre,heights", [(STRAIGHT, [1.0]), (CHAMFERED, [0.8, 1.0]), (COUNTERBORED, [0.6])])
def test_chimney_stages_follow_the_hole(centre: tuple[float, float], heights: list[float]) -> None:
    """A straight hole is one stage up to the top; a chamfer adds a second; a counterbore
    ends the chimney at its floor (a face across the band, not a wall)."""
    part = planner.load_part(holed_plate())
    target = _square_target(*centre, 0.2)
    bottom, sep, top, tol = _separator(part, target, planner.Workspace([-6, -6, 3], [6, 6, 9]))
    ch = windows.chimney(part, sep, _hole_loop(bottom, centre), {bottom.id}, top, tol)
    assert [s.height for s in ch.stages] == pytest.approx(heights)
    assert all(len(s.walls) >= 8 for s in ch.stages)
    # the first stage's far loop is the hole itself (radius 0.6), the chamfer's the wider one
    radii = [np.linalg.norm(s.loop[:, :2] - centre, axis=1).max() for s in ch.stages]
    assert radii[0] == pytest.approx(0.6)
    if centre == CHAMFERED:
        assert radii[1] == pytest.approx(0.8)


def test_chimney_stops_where_the_workspace_reaches_into_the_hole() -> None:
    part = planner.load_part(holed_plate())
    target = _square_target(*CHAMFERED, 0.2)
    bottom, sep, _, tol = _separator(part, target, planner.Workspace([-6, -6, 3], [6, 6, 9]))
    # viewpoints allowed down to z = 2.9 could see the target from inside the chamfer
    ch = windows.chimney(part, sep, _hole_loop(bottom, CHAMFERED), {bottom.id}, 0.9, tol)
    assert [s.height for s in ch.stages] == pytest.approx([0.8])


def test_reaches_by_projection_cavity_and_side() -> None:
    """Separator z = 0 facing up, target at z = -1, window the unit square around the
    origin with no chimney: what lies beyond is reached when its projection from the target
    overlaps the window; anything with a vertex before the plane is kept."""
    frame = plane_frame(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    sep = windows.Separator(frame=frame, up=np.array([0.0, 0.0, 1.0]))
    tv = np.array([[-0.1, -0.1, -1], [0.1, -0.1, -1], [0.1, 0.1, -1], [-0.1, 0.1, -1]], float)
    window = Polygon(frame.to_2d(np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)))
    above = np.array([[0, 0, 1], [0.5, 0, 1], [0, 0.5, 1]], float)       # straight above the window
    far = np.array([[9, 9, 1], [9.5, 9, 1], [9, 9.5, 1]], float)         # projects to about (4.5, 4.5)
    grazing = np.array([[2.5, 0, 1], [3, 0, 1], [2.5, 0.5, 1]], float)   # projects to (1.2..1.5, 0): outside
    straddling = np.array([[9, 9, -0.5], [9.5, 9, 1], [9, 9.5, 1]], float)
    occ = windows.Occluders.of(sep, [above, far, grazing, straddling])
    got = windows.reaches(sep, tv, occ, window, [], 1e-9)
    assert got.tolist() == [True, False, False, True]
    # the same window as the exterior of the square: the far and grazing ones are reached
    got = windows.reaches(sep, tv, occ, window, [], 1e-9, exterior=True)
    assert got.tolist() == [False, True, True, True]
    # lying in the window's plane with its material given, a frame around the window is not
    # reached through it (its hull would be), a plate across it is
    ring = np.array([[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], float)
    frame_material = Polygon(frame.to_2d(ring), [frame.to_2d(ring * 0.6)])
    occ = windows.Occluders.of(sep, [ring, ring], [frame_material, Polygon(frame.to_2d(ring))])
    assert windows.reaches(sep, tv, occ, window, [], 1e-9).tolist() == [False, True]


def _check_against_pieces_and_oracle(part: planner.Part, target: planner.Target, ws: planner.Workspace,
                                     occluders: tuple[planner.Part, ...] = (), n: int = 2500) -> planner.Plan:
    plan = planner.plan_visibility(part, target, ws, occluders=occluders)
    plain = planner.plan_visibility(part, target, ws, occluders=occluders, decomposition="pieces")
    assert plan.stats["windows"] is not None and plain.stats["windows"] is None
    assert plan.visible_volume == pytest.approx(plain.visible_volume, rel=1e-8, abs=1e-9 * ws.volume)
    rng = np.random.default_rng(11)
    pts = rng.uniform(ws.lo, ws.hi, size=(n, 3))
    # and points crowded around the region's boundary, where a missing occluder would show
    if len(plan.visible_region.faces):
        surf, _ = trimesh.sample.sample_surface(plan.visible_region, n // 2, seed=2)
        pts = np.vstack([pts, surf + rng.normal(scale=3e-3 * ws.diagonal, size=surf.shape)])
        pts = pts[((pts >= ws.lo) & (pts <= ws.hi)).all(axis=1)]
    truth = oracle_sees([part, *occluders], target, pts)
    got = plan.contains(pts)
    bad = got != truth
    if bad.any():
        d = np.abs(trimesh.proximity.signed_distance(plain.visible_region, pts[bad]))
        assert d.max() <= 1e-3 * ws.diagonal, pts[bad][d.argmax()].tolist()
    assert truth.any() and (~truth).any()
    return plan


@pytest.mark.parametrize("centre", [STRAIGHT, CHAMFERED, COUNTERBORED])
def test_window_plan_equals_the_plain_union_and_the_oracle(centre: tuple[float, float]) -> None:
    part = planner.load_part(holed_plate())
    target = _square_target(centre[0] + 0.1, centre[1] - 0.05, 0.25)
    plan = _check_against_pieces_and_oracle(part, target, planner.Workspace([-6, -6, 3], [6, 6, 9]))
    assert plan.stats["windows"]["chimneys"] == 3


def test_non_convex_target_through_the_windows() -> None:
    part = planner.load_part(holed_plate())
    pts = np.array([[-0.3, -0.3, 0], [0.3, -0.3, 0], [0.3, 0, 0], [0, 0, 0], [0, 0.3, 0], [-0.3, 0.3, 0]], float)
    target = planner.Target.from_polygon(pts)
    assert len(target.pieces) == 2
    _check_against_pieces_and_oracle(part, target, planner.Workspace([-6, -6, 3], [6, 6, 9]))


def test_figure9_windows_keep_the_walls_inside_the_l_holes_hull() -> None:
    """The seed's scene: the enclosure's ceiling separates the cube's top from the space
    above, and its L-shaped hole's reflex corner stands inside the hull of the hole, where
    sight lines past the corner are blocked by its walls."""
    part, target, ws = scenes.figure9()
    plan = _check_against_pieces_and_oracle(part, target, ws, n=4000)
    assert plan.stats["windows"]["chimneys"] == 2 and len(plan.components) == 2


@pytest.mark.parametrize("where", ["in the hole", "above the hole", "beside the plate"])
def test_fixtures_a_window_can_reach_are_kept(where: str) -> None:
    """An extra occluder standing in the chimney's cavity, or above its top, blocks sight
    lines through that hole and must stay; one off to the side changes nothing."""
    part = planner.load_part(holed_plate())
    target = _square_target(*STRAIGHT, 0.25)
    box = {"in the hole": ([-3.2, -0.1, 2.4], [0.3, 0.2, 0.3]),
           "above the hole": ([-3.3, -0.2, 4.0], [0.4, 0.3, 0.2]),
           "beside the plate": ([5.0, 5.0, 4.0], [0.5, 0.5, 0.5])}[where]
    fixture = planner.load_part(trimesh.creation.box(extents=box[1]).apply_translation(
        np.asarray(box[0]) + np.asarray(box[1]) / 2), name="fixture")
    _check_against_pieces_and_oracle(part, target, planner.Workspace([-6, -6, 3], [6, 6, 9]), occluders=(fixture,))


def test_pruned_window_plan_is_conservative() -> None:
    part = planner.load_part(scenes.perforated_plate(4))
    target = _square_target(0.5, 0.5, 0.2)
    ws = planner.Workspace([-4, -4, 2.2], [4, 4, 6.2])
    exact = planner.plan_visibility(part, target, ws)
    pruned = planner.plan_visibility(part, target, ws, prune_depth=1)
    assert exact.stats["windows"]["chimneys"] == 16
    assert pruned.visible_volume < exact.visible_volume
    rng = np.random.default_rng(4)
    pts = rng.uniform(ws.lo, ws.hi, size=(3000, 3))
    if len(pruned.visible_region.faces):
        surf, _ = trimesh.sample.sample_surface(pruned.visible_region, 1500, seed=1)
        pts = np.vstack([pts, surf + rng.normal(scale=1e-4 * ws.diagonal, size=surf.shape)])
    inside = pruned.contains(pts)
    assert inside.any()
    truth = oracle_sees([part], target, pts[inside])
    assert truth.all(), pts[inside][~truth][:3].tolist()


@pytest.mark.parametrize("name", ["fixed_top.ply", "plate_holes.STL"])
def test_real_plates_held_over_a_target(name: str) -> None:
    """The benchmark's scene: the plate flat over a target that is seen only through its
    holes, the workspace above the plate."""
    part = planner.load_part(MESH_DIR / name)
    target, ws = scenes.held_over_target(part)
    plan = _check_against_pieces_and_oracle(part, target, ws, n=1500)
    # every hole of the plate's bottom face is a chimney
    bottom = part.faces[plan.stats["windows"]["separator_face"]]
    assert plan.stats["windows"]["chimneys"] == len(bottom.loops) - 1


def test_window_plan_reports_progress_and_refuses_too_many_regions() -> None:
    part = planner.load_part(scenes.perforated_plate(4))
    target = _square_target(0.5, 0.5, 0.2)
    ws = planner.Workspace([-4, -4, 2.2], [4, 4, 6.2])
    stages: list[str] = []
    plan = planner.plan_visibility(part, target, ws, progress=lambda frac, stage: stages.append(stage))
    assert "windows" in stages and stages[-1] == "done"
    assert plan.stats["convex_regions"] > 5
    with pytest.raises(planner.PlanError) as e:
        planner.plan_visibility(part, target, ws, max_regions=5)
    assert e.value.kind == "too_complex"


@pytest.fixture
def split_on(monkeypatch: pytest.MonkeyPatch) -> None:
    """Plans split the workspace by a partly separating face (``planner.region.SPLIT``)."""
    monkeypatch.setattr(region, "SPLIT", True)


@pytest.mark.parametrize("seed", range(4))
def test_split_by_a_partly_separating_plate_matches_the_whole_plan_and_the_oracle(split_on: None,
                                                                                   seed: int) -> None:
    """A random workspace box that reaches beside and below a perforated plate held over a
    target: the plan split by the plate's plane (far side through the windows, near side as
    usual) has the whole plan's volume, answers as it does, and agrees with the oracle."""
    rng = np.random.default_rng(seed)
    part = planner.load_part(scenes.perforated_plate(3))
    target = _square_target(rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), 0.15)
    lo = np.array([rng.uniform(-5, -3), rng.uniform(-5, -3), rng.uniform(0.5, 1.8)])
    hi = np.array([rng.uniform(3, 5), rng.uniform(3, 5), rng.uniform(4, 7)])
    ws = planner.Workspace(lo, hi)
    plan = planner.plan_visibility(part, target, ws)
    split = plan.stats["split"]
    assert split is not None and 0.05 <= split["far_fraction"] < 1 and plan.stats["windows"] is not None
    region.SPLIT = False
    whole = planner.plan_visibility(part, target, ws)
    assert whole.stats["split"] is None
    assert plan.visible_volume == pytest.approx(whole.visible_volume, rel=1e-8, abs=1e-9 * ws.volume)
    pts = rng.uniform(ws.lo, ws.hi, size=(3000, 3))
    # and points near the split's plane, where the sides meet
    plane_z = part.faces[split["face"]].centroid[2]
    near_plane = pts[:1000].copy()
    near_plane[:, 2] = plane_z + rng.normal(scale=1e-2, size=1000)
    pts = np.vstack([pts, near_plane])
    pts = pts[((pts > ws.lo) & (pts < ws.hi)).all(axis=1)]
    got = plan.contains(pts)
    assert (got == whole.contains(pts)).mean() > 0.999
    truth = oracle_sees(part, target, pts)
    bad = got != truth
    if bad.any():
        d = np.abs(trimesh.proximity.signed_distance(whole.visible_region, pts[bad]))
        assert d.max() <= 1e-3 * ws.diagonal, pts[bad][d.argmax()].tolist()
    assert truth.any() and (~truth).any()


def test_split_needs_the_target_on_one_side_and_part_of_the_workspace_beyond(split_on: None) -> None:
    part = planner.load_part(scenes.perforated_plate(3))
    target = _square_target(0.0, 0.0, 0.15)
    # wholly above the plate: a full separator, no split
    plan = planner.plan_visibility(part, target, planner.Workspace([-4, -4, 2.2], [4, 4, 6]))
    assert plan.stats["split"] is None and plan.stats["windows"] is not None
    # reaching below the plate: split by the plane farthest from the target (the top, z 2.2)
    plan = planner.plan_visibility(part, target, planner.Workspace([-4, -4, 1], [4, 4, 6]))
    assert plan.stats["split"] is not None
    assert part.faces[plan.stats["split"]["face"]].centroid[2] == pytest.approx(2.2)
    # a target above the plate (facing up): what lies in front of it is all on its side
    plan = planner.plan_visibility(part, _square_target(3.8, 0.0, 0.1, z=2.5), planner.Workspace([-4, -4, 0], [4, 4, 6]))
    assert plan.stats["split"] is None
