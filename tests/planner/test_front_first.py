"""planner/region.py's front-to-back regions of a labelled plan (``_regions_front_first``):
the jobs that lie inside a region made nearer the target are left out, and the plan is the
one made with every job: the same volume, the same answers, the oracle's answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import planner
from planner import region
from tests import oracle
from tests.planner.helpers import recessed_faces

MESH_DIR = Path(__file__).resolve().parent.parent / "data" / "meshes"


def _plans(part: planner.Part, target: planner.Target, ws: planner.Workspace,
           monkeypatch: pytest.MonkeyPatch) -> tuple[planner.Plan, planner.Plan]:
    """The plan with every job's regions made at once, and front to back in small rounds."""
    monkeypatch.setattr(region, "BEHIND_MIN_JOBS", 10**9)
    whole = planner.plan_visibility(part, target, ws, max_regions=10**7)
    monkeypatch.setattr(region, "BEHIND_MIN_JOBS", 0)
    monkeypatch.setattr(region, "BEHIND_FIRST_MIN", 16)
    rounds = planner.plan_visibility(part, target, ws, max_regions=10**7)
    return whole, rounds


@pytest.mark.parametrize("rank", [0, 1, 2])
def test_regions_made_front_to_back_plan_what_all_regions_plan(rank: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Whole faces of ``fandisk.obj`` as targets (large targets, whose regions nest; the
    largest face is twelve convex pieces, each left out apart): fewer regions, the same
    volume to 1e-9 of the workspace, the same components, the same answers at viewpoints
    far from the boundary, and the oracle's there."""
    part = planner.load_part(MESH_DIR / "fandisk.obj")
    face = recessed_faces(part)[rank]
    target = planner.Target.from_face(part, face.id)
    b, e = part.bounds, np.ptp(part.bounds, axis=0)
    ws = planner.Workspace(b[0] - 0.7 * e, b[1] + 0.9 * e)
    whole, rounds = _plans(part, target, ws, monkeypatch)
    for plan in (whole, rounds):
        assert plan.stats["face_selection"][part.name] == "silhouette", plan.stats["face_selection"]
        assert plan.stats["cells_uncertain"] == 0
    if rank == 0:
        assert len(target.pieces) > 1
    # fewer regions made: some jobs were left out (for one target piece at least)
    assert rounds.stats["convex_regions"] < whole.stats["convex_regions"], "the test tests nothing"
    assert rounds.stats["faces_hidden"] >= whole.stats["faces_hidden"]
    assert abs(rounds.visible_volume - whole.visible_volume) <= 1e-9 * ws.volume, \
        (rounds.visible_volume, whole.visible_volume)
    assert len(rounds.components) == len(whole.components)

    pts = np.random.default_rng(rank).uniform(ws.lo, ws.hi, size=(800, 3))
    dist = np.full(len(pts), np.inf)
    for mesh in (whole.visible_region, whole.occluded_region):
        if len(mesh.faces):
            dist = np.minimum(dist, np.abs(trimesh.proximity.signed_distance(mesh, pts)))
    far = dist > 1e-3 * ws.diagonal
    got = rounds.contains(pts)
    assert np.array_equal(got[far], whole.contains(pts)[far])
    front = (pts - target.polygon[0]) @ target.normal > 0
    outside = np.array([not part.mesh.contains(pts[i:i + 1])[0] for i in range(len(pts))])
    check = far & front & outside
    samples = oracle.target_samples(target.polygon, target.holes)
    truth = oracle.sees_whole_target(pts[check], samples, np.asarray(part.mesh.triangles), target.normal,
                                     target.polygon[0], target_loops=[target.polygon, *target.holes])
    assert check.sum() > 200 and truth.any() and not truth.all()
    assert np.array_equal(got[check], truth), int(np.count_nonzero(got[check] != truth))



class _Stop(Exception):
    pass


def test_the_inside_test_is_the_rule_and_checks_the_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    """``region._inside_any`` names the point sets inside some holder by the depth (every
    point at least that far inside each of its planes), pair by pair as a loop would, in
    holder blocks of any size; and it calls ``tick()`` between blocks, so a budget that
    raises there stops it."""
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(11)
    rows, boxes = [], []
    for _ in range(150):
        q = rng.uniform(-1.5, 1.5, 3) + rng.uniform(0.05, 0.4) * rng.normal(size=(12, 3))
        h = ConvexHull(q).equations
        rows.append(np.column_stack([h[:, :3], -h[:, 3]]))
        boxes.append((q[ConvexHull(q).vertices].min(axis=0), q[ConvexHull(q).vertices].max(axis=0)))
    sets = [rng.uniform(-1.5, 1.5, 3) + 0.05 * rng.normal(size=(3, 3)) for _ in range(600)]
    depth = rng.choice([1e-9, 0.02, 0.2], len(sets))
    want = np.array([any(((p @ r[:, :3].T - r[:, 3]) <= -d).all() for r in rows) for p, d in zip(sets, depth)])
    assert 0 < want.sum() < len(sets)
    for block in (1, 7, 64, 1000):
        monkeypatch.setattr(region, "INSIDE_BLOCK", block)
        assert np.array_equal(region._inside_any(sets, depth, rows, boxes), want)
    monkeypatch.setattr(region, "INSIDE_BLOCK", 7)
    calls: list[int] = []

    def tick() -> None:
        calls.append(1)
        if len(calls) == 3:
            raise _Stop

    with pytest.raises(_Stop):
        region._inside_any(sets, depth, rows, boxes, tick)
