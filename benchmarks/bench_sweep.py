"""Sweep of arrangements the other benchmarks do not build (issue 12's first target).

On every mesh in ``tests/data/meshes/``: targets on the three largest *recessed* planar faces
(faces with some of the part in front of them), each as a small triangle inside the face and
as the whole face, with two workspaces: ``Workspace.around(part)`` and a box 1.5 × the
part's extents around it (the part's bounding box grown by 1.5 extents on every side).
Each case runs in its own child process (so its wall time and peak memory are its own) with
a time budget of ``--timeout`` seconds for the plan (``planner.Budget``: a plan past it is
refused, ``too_complex``), and is checked against the independent oracle
(``tests/oracle.py``) at viewpoints drawn uniformly in the workspace: a disagreement counts
when the viewpoint lies farther than 1e-3 × the workspace diagonal from the region's
boundary.

    python benchmarks/bench_sweep.py [--meshes a.STL b.obj] [--timeout 120] [--quick]
                                     [--targets small face] [--prisms cheaper|always|never]

Prints one line a case, the slowest five, and the targets' pass/fail: every case exact
(no refusal), ``cells_uncertain`` 0, 0 far disagreements, at most 30 s each. Not a test:
nothing is asserted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.oracle_check import run_child  # noqa: E402

MESHES = ROOT / "tests" / "data" / "meshes"
LIMIT_S = 30.0

CHILD = r"""
import json, resource, sys, time
import numpy as np
import trimesh
from shapely.geometry import Polygon
sys.path.insert(0, ".")
import planner
from planner.polygon import plane_frame
from benchmarks.oracle_check import check_plan
from tests.planner.helpers import recessed_faces

path, face_rank, kind, ws_kind, n_pts = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4], int(sys.argv[5])
budget = planner.Budget(seconds=float(sys.argv[6]))
from planner import region
region.PRISMS = sys.argv[7]
part = planner.load_part(path)
ext = float(np.ptp(part.bounds, axis=0).max())
recessed = recessed_faces(part)
if face_rank >= len(recessed):
    print(json.dumps({"skipped": "fewer recessed faces"})); sys.exit(0)
face = recessed[face_rank]
if kind == "face":
    target = planner.Target.from_face(part, face.id)
else:
    fr = plane_frame(face.normal, face.centroid)
    poly = Polygon(fr.to_2d(face.loops[0]), [fr.to_2d(h) for h in face.loops[1:]])
    c = np.array(poly.representative_point().coords[0])
    r = min(0.05 * ext, 0.5 * float(np.sqrt(poly.area)))
    tri = lambda r: c + r * np.array([[np.cos(a), np.sin(a)] for a in (0.3, 2.4, 4.5)])
    while not poly.contains(Polygon(tri(r))):
        r *= 0.6
    target = planner.Target.from_polygon(fr.to_3d(tri(r)))
if ws_kind == "around":
    ws = planner.Workspace.around(part)
else:
    b = part.bounds
    e = np.ptp(b, axis=0)
    ws = planner.Workspace(b[0] - 1.5 * e, b[1] + 1.5 * e)
out = {"face": face.id, "target_size": target.size}
t0 = time.perf_counter()
try:
    plan = planner.plan_visibility(part, target, ws, max_regions=10**7, budget=budget)
except planner.PlanError as exc:
    out.update(seconds=time.perf_counter() - t0, refused=f"{exc.kind}: {exc}")
    print(json.dumps(out)); sys.exit(0)
out["seconds"] = time.perf_counter() - t0
out["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
st = plan.stats
out.update(selection=next(iter(st["face_selection"].values())), regions=st["convex_regions"],
           uncertain=st["cells_uncertain"], fallback=st["silhouette_fallback"],
           refined=st.get("cells_refined", {}).get("faces_added", 0),
           visible_fraction=plan.visible_volume / ws.volume)
out.update(check_plan(plan, part, target, ws, np.random.default_rng(face.id), n_pts))
print(json.dumps(out))
"""


#: seconds a case's child is given beyond the plan's budget, for the oracle's check (400
#: viewpoints against the counter's 84,000 triangles take about a minute)
CHECK_S = 600.0


def run_case(mesh: Path, rank: int, kind: str, ws_kind: str, timeout: float, n_pts: int,
             prisms: str = "cheaper") -> dict:
    """One case in a child process: the plan with a budget of ``timeout`` s
    (``planner.region.PRISMS`` = ``prisms``), then its check."""
    return run_child(CHILD, [str(mesh), str(rank), kind, ws_kind, str(n_pts), str(timeout), prisms], timeout + CHECK_S, ROOT)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", nargs="*", help="file names in tests/data/meshes (default: all)")
    ap.add_argument("--timeout", type=float, default=120.0, help="each plan's time budget (s)")
    ap.add_argument("--points", type=int, default=400, help="oracle viewpoints per case")
    ap.add_argument("--quick", action="store_true", help="one face, small targets, the 1.5 x box only")
    ap.add_argument("--targets", choices=["small", "face"], nargs="*", default=["small", "face"],
                    help="the kinds of target (default both)")
    ap.add_argument("--prisms", choices=["cheaper", "always", "never"], default="cheaper",
                    help="planner.region.PRISMS: when a right prism is planned by its convex prisms")
    args = ap.parse_args()
    names = args.meshes or sorted(p.name for p in MESHES.iterdir()
                                  if p.suffix.lower() in (".stl", ".obj", ".ply", ".step", ".off"))
    ranks = [0] if args.quick else [0, 1, 2]
    kinds = ["small"] if args.quick else list(args.targets)
    spaces = ["box1.5"] if args.quick else ["around", "box1.5"]
    rows = []
    print(f"{'mesh':24} {'#':>1} {'target':6} {'workspace':9} {'s':>6} {'GiB':>5} {'selection':13} "
          f"{'regions':>7} {'unsure':>6} {'refined':>7} {'vis%':>6} {'oracle':>7} {'far':>4} verdict")
    for name in names:
        for rank in ranks:
            for kind in kinds:
                for ws_kind in spaces:
                    r = run_case(MESHES / name, rank, kind, ws_kind, args.timeout, args.points, args.prisms)
                    if "skipped" in r:
                        continue
                    r.update(mesh=name, rank=rank, kind=kind, ws=ws_kind)
                    ok = ("seconds" in r and "refused" not in r and r.get("uncertain") == 0
                          and r.get("far_disagree") == 0 and r["seconds"] <= LIMIT_S)
                    r["ok"] = ok
                    rows.append(r)
                    if "seconds" in r and "refused" not in r:
                        print(f"{name:24} {rank} {kind:6} {ws_kind:9} {r['seconds']:6.1f} {r['peak_rss_gib']:5.2f} "
                              f"{r['selection']:13} {r['regions']:7d} {r['uncertain']:6d} {r['refined']:7d} "
                              f"{100 * r['visible_fraction']:6.2f} {r['oracle_points']:7d} {r['far_disagree']:4d} "
                              f"{'PASS' if ok else 'FAIL'}", flush=True)
                    else:
                        why = r.get("refused") or r.get("error") or f"stopped after {r.get('timeout')} s"
                        print(f"{name:24} {rank} {kind:6} {ws_kind:9} FAIL: {why}", flush=True)
    timed = sorted((r for r in rows if "seconds" in r), key=lambda r: -r["seconds"])
    print("\nslowest five:")
    for r in timed[:5]:
        print(f"  {r['seconds']:6.1f} s  {r['mesh']} face rank {r['rank']} {r['kind']} {r['ws']}")
    n_ok = sum(r["ok"] for r in rows)
    print(f"\n{n_ok} of {len(rows)} cases pass (exact, cells_uncertain 0, 0 far oracle disagreements, "
          f"<= {LIMIT_S:.0f} s): {'PASS' if n_ok == len(rows) else 'FAIL'}")


if __name__ == "__main__":
    main()
