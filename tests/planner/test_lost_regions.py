"""What a union of occluded regions lost is found and put back (``planner.csg.lost``,
``planner.region``'s ``_restore_lost``).

manifold3d united ten convex occluded regions of ``fixed_top.ply`` in one batch 3,300 cubic
units short of the same regions united one by one, and the plan's meshes called that piece
visible while its exact point test (``Plan.contains``) did not. Here the loss is made on
purpose: a piece cut out of the union by hand must be found by probing the exact regions
inside what the union leaves, and the plan must come out as if nothing had been lost.
"""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest
import trimesh

import planner
from planner import csg, region
from planner.booleans import box_manifold, union
from planner.convex import box_halfspaces
from tests.planner.helpers import step_part

BOX_LO, BOX_HI = np.zeros(3), np.full(3, 10.0)


def _cubes(seed: int, n: int) -> list[csg.Node]:
    """``n`` random boxes inside the 10-unit box, as convex nodes."""
    rng = np.random.default_rng(seed)
    front = box_halfspaces(BOX_LO, BOX_HI)
    out = []
    for _ in range(n):
        lo = rng.uniform(0.5, 7.0, 3)
        node = csg.convex_node(box_halfspaces(lo, lo + rng.uniform(0.5, 2.5, 3)), front, 1e-9)
        assert node is not None
        out.append(node)
    return out


@pytest.mark.parametrize("seed", range(8))
def test_lost_names_the_regions_holding_a_piece_the_union_lost(seed: int) -> None:
    """Twelve random boxes: their union's complement holds nothing of them. A cube cut out
    of the union inside one of the boxes (what the faulty batch did: a piece gone from the
    middle of the occluded space, a component of the complement of its own) is found, and
    the boxes named each hold some of it. A closed mesh removed whole but left
    out of the union is found too."""
    nodes = _cubes(seed, 12)
    box = box_manifold(box_halfspaces(BOX_LO, BOX_HI), 1e-9)
    solid_union = union([n.manifold() for n in nodes])
    whole = box - solid_union
    assert csg.lost(whole, nodes, 1e-9) == ([], [])
    rng = np.random.default_rng(seed)
    for k in rng.choice(len(nodes), 4, replace=False):
        n = nodes[k]
        size = 0.2 * float(np.min(n.hi - n.lo))
        lo = rng.uniform(n.lo + size, n.hi - 2 * size)
        cavity = manifold3d.Manifold.cube([size] * 3).translate(list(lo))
        found, solids = csg.lost(box - (solid_union - cavity), nodes, 1e-9)
        assert solids == [] and found, f"seed {seed}: the cavity in box {k} was not found"
        assert all((f.manifold() ^ cavity).volume() > 1e-9 for f in found), f"seed {seed}: a box not holding it named"
        # the same cavity where a closed mesh removed whole lies: named as well
        solid = trimesh.creation.box(bounds=[lo, lo + size])
        assert csg.lost(box - (solid_union - cavity), nodes, 1e-9, [solid])[1] == [0]


def test_a_plan_whose_union_lost_a_piece_gets_it_back(monkeypatch: pytest.MonkeyPatch) -> None:
    """A piece of the wall's shadow cut out of the occluded union (as a faulty boolean
    would) is put back: the same visible volume and components as the plan without the
    fault, ``regions_restored`` counts what was subtracted again; with the restoring turned
    off the piece shows as a visible component that the exact test calls occluded."""
    part = step_part()
    target = planner.Target.from_polygon([[0.3, -0.3, 0.0], [0.9, -0.3, 0.0], [0.6, 0.3, 0.0]])
    ws = planner.Workspace([-3.0, -3.0, -2.0], [5.0, 3.0, 4.0])
    good = planner.plan_visibility(part, target, ws)
    assert good.stats["regions_restored"] == 0
    hole = manifold3d.Manifold.cube([0.4, 0.4, 0.4]).translate([-2.8, -0.2, 3.2])  # behind the wall, high up
    centre = np.array([[-2.6, 0.0, 3.4]])
    assert not good.contains(centre).any()
    real = region._occluded_solid

    def faulty(*args, **kwargs):  # type: ignore[no-untyped-def]
        return real(*args, **kwargs) - hole

    monkeypatch.setattr(region, "_occluded_solid", faulty)
    got = planner.plan_visibility(part, target, ws)
    assert got.stats["regions_restored"] >= 1
    assert got.visible_volume == pytest.approx(good.visible_volume, rel=0, abs=1e-9 * ws.volume)
    assert len(got.components) == len(good.components)
    monkeypatch.setattr(region, "LOST_ROUNDS", 0)
    faulty_plan = planner.plan_visibility(part, target, ws)
    assert faulty_plan.visible_volume == pytest.approx(good.visible_volume + hole.volume(), rel=1e-9)
    assert not faulty_plan.contains(centre).any()
