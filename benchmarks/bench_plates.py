"""Benchmark of issue 12's plate target: plates held over a target with the workspace reaching
beside and below the plate (``planner.scenes.held_over_target(part, reach=0.3)``: 0.3 x the
plate's largest extent beyond its footprint, and down to 0.3 x the drop above the target), so
the plate's plane separates the target from part of the workspace only.

For ``plate_holes.STL``, ``fixed_top.ply``, the 121-hole perforated plate and the same with
counterbored holes (not one of the issue's three plates: a 2.5-D part): the exact plan
as it runs by default, and split by the plate's plane (``planner.region.SPLIT``: the far side
through the windows, the near side as usual), and for a plate planned by its convex prisms
(``planner.prisms``) also by its faces (``planner.region.PRISMS = "never"``), against the
Embree generate-and-test baseline
(``bench_planner.baseline``) at grid spacings down to 0.5 % of the workspace diagonal, all in
one run; the time ratio (target >= 10 at 0.5 %), the two plans' volumes, and each plan's
disagreements with the independent oracle (``tests/oracle.py``) on random viewpoints farther
than 1e-3 x diagonal from the region's boundary.

    python benchmarks/bench_plates.py [--spacings 0.02 0.01 0.005] [--points 1500]

Not a test: it prints figures; nothing is asserted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_planner import baseline  # noqa: E402

import planner  # noqa: E402
from planner import region, scenes  # noqa: E402
from tests import oracle  # noqa: E402

MESHES = ROOT / "tests" / "data" / "meshes"


def plate(name: str) -> planner.Part:
    """The plate ``name``: a mesh file in tests/data/meshes, ``plate121``, or ``plate121cb``
    (its holes counterbored: a stack of two prisms)."""
    if name == "plate121":
        return planner.load_part(scenes.perforated_plate(11), name="plate121")
    if name == "plate121cb":  # counterbored from the top, half the plate deep
        return planner.load_part(scenes.perforated_plate(11, counterbore=0.5), name="plate121cb")
    return planner.load_part(MESHES / name)


def timed_plan(part: planner.Part, target: planner.Target, ws: planner.Workspace,
               split: bool, prisms: str = "cheaper") -> tuple[planner.Plan, float]:
    saved = region.SPLIT, region.PRISMS
    region.SPLIT, region.PRISMS = split, prisms  # type: ignore[assignment]
    try:
        t0 = time.perf_counter()
        plan = planner.plan_visibility(part, target, ws, max_regions=10**7)
        return plan, time.perf_counter() - t0
    finally:
        region.SPLIT, region.PRISMS = saved


def far_disagreements(plan: planner.Plan, truth: np.ndarray, pts: np.ndarray) -> int:
    got = plan.contains(pts)
    far = np.ones(len(pts), dtype=bool)
    if len(plan.visible_region.faces):
        far = np.abs(trimesh.proximity.signed_distance(plan.visible_region, pts)) > 1e-3 * plan.workspace.diagonal
    return int(np.count_nonzero((got != truth) & far))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plates", nargs="*", default=["plate_holes.STL", "fixed_top.ply", "plate121", "plate121cb"])
    ap.add_argument("--spacings", type=float, nargs="*", default=[0.02, 0.01, 0.005])
    ap.add_argument("--points", type=int, default=1500, help="oracle viewpoints per plate")
    ap.add_argument("--reach", type=float, default=0.3)
    args = ap.parse_args()
    finest = min(args.spacings)
    for name in args.plates:
        part = plate(name)
        target, ws = scenes.held_over_target(part, reach=args.reach)
        plans = {split: timed_plan(part, target, ws, split) for split in (False, True)}
        if plans[False][0].stats["face_selection"].get(part.name) == "prisms":
            plans["faces"] = timed_plan(part, target, ws, False, prisms="never")
        pts = np.random.default_rng(0).uniform(ws.lo, ws.hi, size=(args.points, 3))
        samples = oracle.target_samples(target.polygon, target.holes)
        truth = oracle.sees_whole_target(pts, samples, np.asarray(part.mesh.triangles), target.normal,
                                         target.polygon[0], target_loops=[target.polygon, *target.holes])
        print(f"== {name}: {len(part.mesh.faces)} triangles; workspace {np.round(ws.lo, 1).tolist()} .. "
              f"{np.round(ws.hi, 1).tolist()}")
        for split, (plan, t) in plans.items():
            sp = plan.stats["split"]
            how = (f"split by face {sp['face']} ({sp['far_fraction']:.0%} of the workspace beyond: "
                   f"{sp['far_regions']} + {sp['near_regions']} regions)") if sp else \
                f"whole ({plan.stats['face_selection']})"
            kind = {False: "default", True: "split", "faces": "by faces, not prisms"}[split]
            print(f"   plan {kind}: {t:6.2f} s, {plan.stats['convex_regions']} "
                  f"regions, {how}; visible volume {plan.visible_volume:.6g}; oracle disagreements "
                  f"{far_disagreements(plan, truth, pts)} of {len(pts)}")
        t_default = plans[False][1]
        for s in args.spacings:
            grid, vis, t_base = baseline(part.mesh, target, ws, s)
            ratio = t_base / t_default
            mark = (" PASS" if ratio >= 10 else " FAIL") if s == finest else ""
            print(f"   baseline spacing {s:.3%}: {len(grid):>9} viewpoints, {t_base:7.2f} s; default plan "
                  f"{ratio:6.2f}x faster, split {t_base / plans[True][1]:6.2f}x (target >= 10 at 0.5 %){mark}")


if __name__ == "__main__":
    main()
