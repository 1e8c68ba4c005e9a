"""Benchmark of issue 12's counter target: ``counter.unitsmm.STL`` with a small triangle
target on its recessed faces (as ``benchmarks/bench_sweep.py`` builds them: the largest
faces with part of the mesh in front of them, a triangle inside the face at most 5 % of the
part's extent across, workspace the bounding box grown by 1.5 × the extents on every side),
planned with the union as it was (the baseline: manifold3d left one lazy tree of every
k-means cluster and the last batch joining all the second-level groups,
``planner.booleans.EAGER_CLUSTERS`` off and ``TOP_GROUPS`` None, and the convex regions
made in this process, ``planner.region.PARALLEL_MIN_JOBS`` out of reach) and as it is now,
alternately in one run, ``--repeat`` times each.

    python benchmarks/bench_counter.py [--ranks 0 2] [--repeat 2] [--workspace box1.5|around]

Printed per plan: wall seconds, the union's seconds, the other stages, the convex regions,
``cells_uncertain``, and the visible volume; per face the best times of each and the largest
relative difference of the visible volumes against the baseline. The target of issue 12 is
at most 10 s wall. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import planner  # noqa: E402
from planner import booleans, pool, region  # noqa: E402
from planner.polygon import plane_frame  # noqa: E402
from tests.planner.helpers import recessed_faces  # noqa: E402

MESH = ROOT / "tests" / "data" / "meshes" / "counter.unitsmm.STL"
LIMIT_S = 10.0


def small_target(part: planner.Part, rank: int) -> tuple[int, planner.Target]:
    """The face id and the small triangle target on the ``rank``-th largest recessed face
    (``bench_sweep``'s construction)."""
    ext = float(np.ptp(part.bounds, axis=0).max())
    face = recessed_faces(part)[rank]
    fr = plane_frame(face.normal, face.centroid)
    poly = Polygon(fr.to_2d(face.loops[0]), [fr.to_2d(h) for h in face.loops[1:]])
    c = np.array(poly.representative_point().coords[0])
    r = min(0.05 * ext, 0.5 * float(np.sqrt(poly.area)))

    def tri(r: float) -> np.ndarray:
        return c + r * np.array([[np.cos(a), np.sin(a)] for a in (0.3, 2.4, 4.5)])

    while not poly.contains(Polygon(tri(r))):
        r *= 0.6
    return face.id, planner.Target.from_polygon(fr.to_3d(tri(r)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranks", type=int, nargs="*", default=[0, 2], help="recessed-face ranks")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--workspace", choices=["box1.5", "around"], default="box1.5")
    args = ap.parse_args()
    part = planner.load_part(MESH)
    parallel_min = region.PARALLEL_MIN_JOBS
    b = np.asarray(part.bounds)
    e = np.ptp(b, axis=0)
    ws = planner.Workspace(b[0] - 1.5 * e, b[1] + 1.5 * e) if args.workspace == "box1.5" \
        else planner.Workspace.around(part)
    print(f"cores {pool.available_cores()}")
    print(f"{'face':>5} {'run':9} {'s':>6} {'union s':>7} {'other s':>7} {'regions':>7} {'unsure':>6} visible volume")
    for rank in args.ranks:
        fid, target = small_target(part, rank)
        best: dict[str, float] = {}
        vols: dict[str, float] = {}
        for _ in range(args.repeat):
            for name, eager in (("baseline", False), ("now", True)):
                booleans.EAGER_CLUSTERS = eager
                booleans.TOP_GROUPS = booleans.UNION_GROUP if eager else None
                region.PARALLEL_MIN_JOBS = parallel_min if eager else 10**12
                t0 = time.perf_counter()
                plan = planner.plan_visibility(part, target, ws, max_regions=10**7)
                wall = time.perf_counter() - t0
                st = plan.stats
                u = st["timings_s"]["union"]
                print(f"{fid:5d} {name:9} {wall:6.2f} {u:7.2f} {wall - u:7.2f} {st['convex_regions']:7d} "
                      f"{st['cells_uncertain']:6d} {plan.visible_volume!r}", flush=True)
                best[name] = min(best.get(name, np.inf), wall)
                vols[name] = plan.visible_volume
        booleans.EAGER_CLUSTERS, booleans.TOP_GROUPS = True, booleans.UNION_GROUP
        region.PARALLEL_MIN_JOBS = parallel_min
        rel = abs(vols["now"] - vols["baseline"]) / max(abs(vols["baseline"]), 1e-300)
        print(f"face {fid} (target {target.size:.1f} mm): best baseline {best['baseline']:.2f} s, now "
              f"{best['now']:.2f} s ({best['baseline'] / best['now']:.2f}x); volumes' relative difference "
              f"{rel:.1e}; {'PASS' if best['now'] <= LIMIT_S else 'FAIL'} (<= {LIMIT_S:.0f} s)", flush=True)
    print(f"peak memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB")


if __name__ == "__main__":
    main()
