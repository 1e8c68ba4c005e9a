"""Benchmark of issue 3's targets, printed from one run on this machine.

1. ``counter.unitsmm.STL`` (about 84k triangles), a 10 mm target on the floor of the recess
   in its underside: exact plan wall time (limit 20 s) and peak resident memory (limit
   4 GiB), in a child process so that its memory is measured alone; then the oracle's
   verdict on viewpoints aimed past the threaded studs.
2. ``plate_holes.STL`` and ``fixed_top.ply`` held flat over a target that is seen only
   through their holes: the exact plan against an Embree generate-and-test baseline
   (``bench_planner.baseline``) at grid spacings down to 0.5 % of the workspace diagonal;
   the time ratio, and each method's disagreement with the independent oracle
   (``tests/oracle.py``) on random viewpoints (for the planner: points farther than
   1e-3 × diagonal from its region boundary; the baseline answers with its nearest grid
   point).
3. A perforated plate with 11 x 11 = 121 holes: pruned (depth 1) against exact, the time
   ratio and the oracle's count of false-visible points in the pruned region.

    python benchmarks/bench_trees.py [--quick]

Not a test: it prints figures and the pass/fail of each target; nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # tests/ is a package: from tests import oracle
sys.path.insert(0, str(ROOT / "benchmarks"))

import planner  # noqa: E402
from bench_planner import baseline  # noqa: E402
from planner import scenes  # noqa: E402
from tests import oracle  # noqa: E402

MESHES = ROOT / "tests" / "data" / "meshes"

COUNTER_CHILD = r"""
import json, resource, sys, time
import numpy as np
from shapely.geometry import Polygon
import planner
from planner.polygon import plane_frame
part = planner.load_part(sys.argv[1])
floor = max((f for f in part.faces if f.normal[2] < -0.999), key=lambda f: f.area)
fr = plane_frame(floor.normal, floor.centroid)
poly = Polygon(fr.to_2d(floor.loops[0]), [fr.to_2d(h) for h in floor.loops[1:]])
c = np.array(poly.centroid.coords[0])
sq = np.array([[-5, -5], [5, -5], [5, 5], [-5, 5]], float) + c
target = planner.Target.from_polygon(fr.to_3d(sq))
t0 = time.perf_counter()
out = {"triangles": len(part.mesh.faces), "floor_face": floor.id}
try:
    plan = planner.plan_visibility(part, target, max_regions=int(sys.argv[2]))
    out.update(seconds=time.perf_counter() - t0, components=len(plan.components),
               stats={k: v for k, v in plan.stats.items() if k != "timings_s"},
               timings=plan.stats["timings_s"])
except planner.PlanError as exc:
    out.update(seconds=time.perf_counter() - t0, refused=str(exc))
out["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
if "refused" not in out:
    # the oracle on viewpoints aimed past the part's vertices below the target plane (where
    # the shadows are) and uniform ones: false-visible points, at any distance
    sys.path.insert(0, ".")
    from tests import oracle
    rng = np.random.default_rng(0)
    v = part.mesh.vertices[(part.mesh.vertices - target.polygon[0]) @ target.normal > 1e-6]
    tc = target.centroid
    pick = v[rng.integers(0, len(v), 600)]
    pts = tc + (pick - tc) * rng.uniform(1.0, 3.0, 600)[:, None] + rng.normal(0, 1.5, (600, 3))
    ws = plan.workspace
    pts = np.vstack([pts, rng.uniform(ws.lo, ws.hi, (300, 3))])
    pts = pts[((pts > ws.lo) & (pts < ws.hi)).all(1) & ((pts - tc) @ target.normal > 1e-3)]
    tris = np.asarray(part.mesh.triangles)
    tris = tris[((tris - target.polygon[0]) @ target.normal).max(axis=1) > 1e-6]
    truth = oracle.sees_whole_target(pts, oracle.target_samples(target.polygon, target.holes), tris,
                                     target.normal, target.polygon[0],
                                     target_loops=[target.polygon, *target.holes])
    got = plan.contains(pts)
    out.update(oracle_points=int(len(pts)), false_visible=int((got & ~truth).sum()),
               false_occluded=int((~got & truth).sum()))
print(json.dumps(out))
"""


def counter_case(timeout: float) -> None:
    print("== 1. counter.unitsmm.STL, target on the underside recess floor")
    try:
        res = subprocess.run([sys.executable, "-c", COUNTER_CHILD, str(MESHES / "counter.unitsmm.STL"),
                              "1000000"], capture_output=True, text=True, timeout=timeout, cwd=ROOT)
        out = json.loads(res.stdout.strip().splitlines()[-1])
        verdict = "PASS" if out.get("seconds", 1e9) <= 20 and "refused" not in out else "FAIL"
        print(f"   exact plan: {out['seconds']:.1f} s (target 20 s) {verdict}; peak RSS "
              f"{out['peak_rss_gib']:.2f} GiB (target 4 GiB); {json.dumps(out.get('stats', out.get('refused')))}")
        if "oracle_points" in out:
            print(f"   oracle: {out['false_visible']} false-visible and {out['false_occluded']} false-occluded "
                  f"of {out['oracle_points']} viewpoints (the false-occluded ones lie at the boundary)")
    except subprocess.TimeoutExpired:
        print(f"   exact plan: did not finish in {timeout:.0f} s (target 20 s) FAIL")


def held_over_target(name: str) -> tuple[planner.Part, planner.Target, planner.Workspace]:
    """The plate, a square target 10 units below it under one hole (facing the plate), and
    the workspace above the plate: the target is seen only through the holes."""
    part = planner.load_part(MESHES / name)
    return (part, *scenes.held_over_target(part))


def oracle_truth(part: planner.Part, target: planner.Target, pts: np.ndarray) -> np.ndarray:
    samples = oracle.target_samples(target.polygon, target.holes)
    return oracle.sees_whole_target(pts, samples, np.asarray(part.mesh.triangles), target.normal,
                                    target.polygon[0], target_loops=[target.polygon, *target.holes])


def plate_case(name: str, spacings: list[float], n_check: int) -> None:
    part, target, ws = held_over_target(name)
    t0 = time.perf_counter()
    plan = planner.plan_visibility(part, target, ws)
    t_plan = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    pts = rng.uniform(ws.lo, ws.hi, size=(n_check, 3))
    truth = oracle_truth(part, target, pts)
    got = plan.contains(pts)
    far = np.ones(len(pts), dtype=bool)
    if len(plan.visible_region.faces):
        far = np.abs(trimesh.proximity.signed_distance(plan.visible_region, pts)) > 1e-3 * ws.diagonal
    bad_plan = int(np.count_nonzero((got != truth) & far))
    w = plan.stats["windows"] or {}
    print(f"== 2. {name} held over a target: exact plan {t_plan:.2f} s, {len(plan.components)} "
          f"component(s), {plan.stats['convex_regions']} convex regions ({w.get('windows', 0)} windows, "
          f"{w.get('chimneys', 0)} chimneys, occluders kept {w.get('occluders_reached', 0)} times "
          f"of {plan.stats['face_jobs']}); oracle disagreements "
          f"{bad_plan} of {len(pts)} (farther than 1e-3 x diagonal from the boundary)")
    for s in spacings:
        grid, vis, t_base = baseline(part.mesh, target, ws, s)
        near = cKDTree(grid).query(pts)[1]
        bad_base = int(np.count_nonzero(vis[near] != truth))
        ratio = t_base / t_plan
        mark = (" PASS" if ratio >= 10 else " FAIL") if s == min(spacings) else ""
        print(f"   baseline spacing {s:.3%}: {len(grid):>9} viewpoints, {t_base:7.2f} s, "
              f"ratio {ratio:6.2f} (target >= 10 at 0.5 %){mark}; oracle disagreements {bad_base}")


def pruning_case(n: int, n_check: int) -> None:
    part = planner.load_part(scenes.perforated_plate(n))
    target = planner.Target.from_polygon([[-0.25, -0.25, 0], [0.25, -0.25, 0], [0.25, 0.25, 0], [-0.25, 0.25, 0]])
    ws = planner.Workspace([-n, -n, 2.2], [n, n, 2.2 + n])
    t0 = time.perf_counter()
    exact = planner.plan_visibility(part, target, ws, max_regions=10**6)
    t_exact = time.perf_counter() - t0
    t0 = time.perf_counter()
    pruned = planner.plan_visibility(part, target, ws, prune_depth=1, max_regions=10**6)
    t_pruned = time.perf_counter() - t0
    rng = np.random.default_rng(1)
    pts = rng.uniform(ws.lo, ws.hi, size=(n_check, 3))
    inside = pruned.contains(pts)
    false_visible = int(np.count_nonzero(~oracle_truth(part, target, pts[inside]))) if inside.any() else 0
    ratio = t_exact / t_pruned
    print(f"== 3. plate with {n * n} holes: exact {t_exact:.2f} s ({exact.visible_volume:.4g} visible), "
          f"pruned depth 1 {t_pruned:.2f} s ({pruned.visible_volume:.4g} visible, given up <= "
          f"{pruned.volume_given_up_bound:.4g}); ratio {ratio:.2f} (target >= 2) "
          f"{'PASS' if ratio >= 2 else 'FAIL'}; false-visible {false_visible} of {int(inside.sum())} "
          f"pruned-region points")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="coarser baselines, fewer oracle points")
    ap.add_argument("--counter-timeout", type=float, default=None,
                    help="seconds to wait for the counter plan (default 600, 120 with --quick)")
    args = ap.parse_args()
    spacings = [0.02, 0.01] if args.quick else [0.02, 0.01, 0.005]
    n_check = 500 if args.quick else 2000
    counter_case(timeout=args.counter_timeout or (120 if args.quick else 600))
    for name in ("plate_holes.STL", "fixed_top.ply"):
        plate_case(name, spacings, n_check)
    pruning_case(11, n_check)


if __name__ == "__main__":
    main()
