"""The decomposition trees (loop tree, convex trees), their exact evaluation, and pruning.

The tree evaluation is checked against the plain union of convex pieces (a different
combination of the same convex regions) and against the independent oracle
(``tests/oracle.py``); pruning is checked to be conservative with the oracle.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import planner
from planner import region, scenes
from planner.trees import part_loop_trees
from tests import oracle
from tests.planner.helpers import manifold_mesh, oracle_sees, plate_with_island, prism, square


def _target(cx: float, cy: float, h: float, z: float = 0.0, down: bool = False) -> planner.Target:
    pts = [[x, y, z] for x, y in square(cx, cy, h)]
    return planner.Target.from_polygon(pts[::-1] if down else pts)


def _scene_target(scene: str) -> planner.Target:
    # the island scene is seen from above, so the plate's top (with the pin) is what blocks
    return _target(0.2, 0.1, 1.5, z=10.0, down=True) if scene == "island" else _target(0.3, -0.2, 0.6)


def plate_with_holes(n: int) -> trimesh.Trimesh:
    """A plate (z 2..2.2) with an n x n grid of octagonal through-holes."""
    return scenes.perforated_plate(n)


def l_plate() -> trimesh.Trimesh:
    """An L-shaped plate (a non-convex material polygon with one gulf) at z 1..1.1."""
    return manifold_mesh(prism([(-2, -2), (2, -2), (2, 0), (0, 0), (0, 2), (-2, 2)], 1.0, 1.1))


def _outside_solid(part: planner.Part, pts: np.ndarray) -> np.ndarray:
    return oracle.winding_number(np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces), pts) < 0.5


# --- the trees -------------------------------------------------------------------------

def test_figure9_top_face_loop_and_convex_trees() -> None:
    part, _, _ = scenes.figure9()
    trees = [t for _, t in part_loop_trees(part) if len(t.children) == 2]
    assert len(trees) == 2  # the plate's top and bottom faces each have the two holes
    top = trees[0]
    assert top.material and top.level == 1
    holes = sorted(top.children, key=lambda h: h.polygon.area)
    assert [h.level for h in holes] == [2, 2] and not any(h.material for h in holes)
    small, large = holes
    assert small.convex.children == []  # the square hole is convex
    # the L-shaped hole: its hull less one material gulf (the seed's LH_ch and LH_g)
    assert len(large.convex.children) == 1
    gulf = large.convex.children[0]
    assert gulf.material and gulf.depth == 3
    assert gulf.polygon.area == pytest.approx(18.0 * 18.0 / 2.0)  # the hull's cut corner


def test_island_in_a_hole_makes_three_levels() -> None:
    part = planner.load_part(plate_with_island())
    tops = [t for _, t in part_loop_trees(part) if abs(t.polygon.area - 400.0) < 1e-6]
    tops = [t for t in tops if t.children and t.children[0].children]
    assert len(tops) == 1
    root = tops[0]
    hole = root.children[0]
    island = hole.children[0]
    assert (root.level, hole.level, island.level) == (1, 2, 3)
    assert island.material and island.polygon.area == pytest.approx(16.0)
    assert root.count()["depth"] == 3


# --- exact evaluation ------------------------------------------------------------------

@pytest.mark.parametrize("scene", ["figure9", "island", "holes", "l_plate"])
def test_trees_equal_the_union_of_convex_pieces_and_the_oracle(scene: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # the plates are right prisms, whose convex prisms are the cheaper set (planner.prisms);
    # here their faces' trees are what is compared
    monkeypatch.setattr(region, "PRISMS", "never")
    if scene == "figure9":
        part, target, ws = scenes.figure9()
    else:
        mesh = {"island": plate_with_island, "holes": lambda: plate_with_holes(3),
                "l_plate": l_plate}[scene]()
        part = planner.load_part(mesh)
        target = _scene_target(scene)
        ws = planner.Workspace([-12, -12, -1], [12, 12, 14])
    tree_plan = planner.plan_visibility(part, target, ws, decomposition="trees")
    piece_plan = planner.plan_visibility(part, target, ws, decomposition="pieces")
    assert tree_plan.stats["tree_faces"] > 0
    if scene == "island":  # the island really is evaluated as a level-3 loop
        assert max(t["depth"] for t in tree_plan.trees) == 3
    assert tree_plan.visible_volume == pytest.approx(piece_plan.visible_volume, rel=1e-9, abs=1e-9 * ws.volume)
    assert len(tree_plan.components) == len(piece_plan.components)
    rng = np.random.default_rng(7)
    pts = rng.uniform(ws.lo, ws.hi, size=(2500, 3))
    pts = pts[((pts - target.polygon[0]) @ target.normal > 1e-6 * ws.diagonal) & _outside_solid(part, pts)]
    a, b = tree_plan.contains(pts), piece_plan.contains(pts)
    truth = oracle_sees(part, target, pts)
    # disagreements only within 1e-3 x diagonal of the region boundary
    for got in (a, b):
        bad = got != truth
        if bad.any():
            d = np.abs(trimesh.proximity.signed_distance(tree_plan.visible_region, pts[bad]))
            assert d.max() <= 1e-3 * ws.diagonal, (scene, pts[bad][d.argmax()].tolist())
    assert truth.any() and (~truth).any()


# --- pruning ---------------------------------------------------------------------------

@pytest.mark.parametrize("scene,depth", [("holes", 1), ("l_plate", 1), ("island", 1), ("island", 2)])
def test_pruning_is_conservative(scene: str, depth: int) -> None:
    mesh = {"island": plate_with_island, "holes": lambda: plate_with_holes(3), "l_plate": l_plate}[scene]()
    part = planner.load_part(mesh)
    target = _scene_target(scene)
    ws = planner.Workspace([-12, -12, -1], [12, 12, 14])
    exact = planner.plan_visibility(part, target, ws)
    pruned = planner.plan_visibility(part, target, ws, prune_depth=depth)
    assert pruned.visible_volume <= exact.visible_volume * (1 + 1e-9) + 1e-9 * ws.volume
    given_up = exact.visible_volume - pruned.visible_volume
    assert pruned.volume_given_up_bound >= given_up - 1e-9 * ws.volume
    rng = np.random.default_rng(3)
    pts = rng.uniform(ws.lo, ws.hi, size=(4000, 3))
    # and points crowded near the pruned region's boundary, where a leak would show
    if len(pruned.visible_region.faces):
        surf, _ = trimesh.sample.sample_surface(pruned.visible_region, 1500, seed=1)
        pts = np.vstack([pts, surf + rng.normal(scale=1e-4 * ws.diagonal, size=surf.shape)])
    pts = pts[((pts - target.polygon[0]) @ target.normal > 1e-6 * ws.diagonal) & _outside_solid(part, pts)]
    inside = pruned.contains(pts)
    truth = oracle_sees(part, target, pts[inside])
    assert truth.all(), ("false-visible point in the pruned region", pts[inside][~truth][:3].tolist())
    # pruning must have given something up in these scenes (holes / the gulf filled)
    if (scene, depth) != ("island", 2):
        assert given_up > 0


def test_bad_prune_depth_and_decomposition_are_refused() -> None:
    part, target, ws = scenes.figure9()
    with pytest.raises(planner.PlanError) as e:
        planner.plan_visibility(part, target, ws, prune_depth=0)
    assert e.value.kind == "bad_prune_depth"
    with pytest.raises(planner.PlanError) as e:
        planner.plan_visibility(part, target, ws, decomposition="voxels")
    assert e.value.kind == "bad_decomposition"


def test_faces_hidden_behind_solid_material_are_dropped_exactly() -> None:
    """A cube above a wide solid plate cannot block anything the plate does not: it is
    dropped (stats) and the region is the same as without it."""
    plate = prism(square(0, 0, 3), 2.0, 2.2)
    cube = prism(square(0.5, 0.5, 0.5), 3.0, 4.0)
    target = _target(0.0, 0.0, 0.5)
    ws = planner.Workspace([-8, -8, -1], [8, 8, 9])
    with_cube = planner.plan_visibility(planner.load_part(manifold_mesh(plate + cube)), target, ws)
    without = planner.plan_visibility(planner.load_part(manifold_mesh(plate)), target, ws)
    assert with_cube.stats["faces_hidden"] >= 1
    assert with_cube.visible_volume == pytest.approx(without.visible_volume, rel=1e-9)
    rng = np.random.default_rng(5)
    pts = rng.uniform(ws.lo, ws.hi, size=(1500, 3))
    part = planner.load_part(manifold_mesh(plate + cube))
    pts = pts[((pts - target.polygon[0]) @ target.normal > 1e-6 * ws.diagonal) & _outside_solid(part, pts)]
    truth = oracle_sees(part, target, pts)
    got = with_cube.contains(pts)
    bad = got != truth
    if bad.any():
        d = np.abs(trimesh.proximity.signed_distance(with_cube.visible_region, pts[bad]))
        assert d.max() <= 1e-3 * ws.diagonal
    assert truth.any()
