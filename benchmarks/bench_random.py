"""Random arrangements on the real parts, each checked by the independent oracle.

``bench_sweep.py`` plans fixed arrangements (the three largest recessed faces, two
workspaces). This one draws them, one seed a case, so that a change is tried on scenes no
benchmark was tuned on:

- a mesh of ``tests/data/meshes/`` (round robin; the counter only with ``--counter``), with
  ``--move K`` turned by a random rotation and moved ``K`` × its largest extent in a random
  direction (a part placed in a robot cell's or an assembly's frame), with ``--gaps F`` a
  share ``F`` of its triangles left out (an open mesh, as a faulty export gives);
- a face: among the 60 largest recessed ones (some of the part in front of them), or, one
  case in five, among the 60 largest faces of any kind;
- a target on it: a triangle, a quadrilateral, a star of 5-8 points, a star with a square
  hole, sized 10^-2.5 to 10^-0.8 of the part's extent and shrunk until the face holds it,
  or the whole face;
- a workspace: a random box ``[lo + u e, hi + w e]`` (``u`` in [-1.5, 0.3], ``w`` in
  [-0.3, 1.5] per axis, so it may cut through the part), ``Workspace.around(part)``, the
  part's box grown by 1.5 extents, or a small box in front of the target.

Each case runs in its own child process with a plan budget of ``--timeout`` s and is
checked at ``--points`` viewpoints drawn in the workspace (outside the part, in front of the
target) by ``oracle_check.check_plan``: a disagreement counts when the viewpoint lies
farther than 1e-3 × the workspace diagonal from the region's boundary.

    python benchmarks/bench_random.py [--cases 130] [--seed 1000] [--timeout 60] [--points 300]
                                      [--meshes a.STL b.obj] [--counter] [--move K] [--gaps F]

Prints one line a case, the failures (refused, unsure cells, far disagreements, an error),
the plans whose union lost regions that were put back (``stats["regions_restored"]``), the
slowest five and the counts. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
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
from shapely.geometry import Point, Polygon
sys.path.insert(0, ".")
import planner
from planner.polygon import plane_frame
from benchmarks.oracle_check import check_plan
from tests.planner.helpers import recessed_faces

path, seed, budget, n_pts, move = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
gaps = float(sys.argv[6])
rng = np.random.default_rng(seed)
part = planner.load_part(path)
if gaps > 0:
    # an open mesh: that share of its triangles left out, as a faulty export leaves gaps
    keep = np.random.default_rng(seed + 1).random(len(part.mesh.faces)) >= gaps
    part = planner.load_part(trimesh.Trimesh(np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces)[keep],
                                             process=False), name=part.name)
if move >= 0:
    # the part turned by a random rotation and moved ``move`` of its extents away
    from scipy.spatial.transform import Rotation
    pose = np.eye(4)
    pose[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    way = np.random.default_rng(seed + 2).normal(size=3)  # (not rng: the same scene as unmoved)
    pose[:3, 3] = move * float(np.ptp(part.bounds, axis=0).max()) * way / np.linalg.norm(way)
    part = planner.load_part(part.mesh.copy().apply_transform(pose), name=part.name)
ext = float(np.ptp(part.bounds, axis=0).max())
faces = sorted(part.faces, key=lambda f: (-f.area, f.id))
recessed = recessed_faces(part)
pool = recessed[:60] if rng.random() < 0.8 and recessed else faces[:60]
face = pool[int(rng.integers(len(pool)))]
kind = str(rng.choice(["tri", "quad", "star", "holed", "face"], p=[0.25, 0.2, 0.25, 0.15, 0.15]))
out = {"face": face.id, "kind": kind}

def skip(why):
    print(json.dumps({"skipped": why})); sys.exit(0)

if kind == "face":
    target = planner.Target.from_face(part, face.id)
else:
    fr = plane_frame(face.normal, face.centroid)
    poly = Polygon(fr.to_2d(face.loops[0]), [fr.to_2d(h) for h in face.loops[1:]])
    if not poly.is_valid or poly.area <= 0:
        skip("face not a valid polygon")
    x0, y0, x1, y1 = poly.bounds
    for _ in range(200):
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if poly.contains(Point(c)):
            break
    else:
        skip("no point inside the face")
    r = ext * 10 ** rng.uniform(-2.5, -0.8)
    turn = rng.uniform(0, 2 * np.pi)
    n_star = int(rng.integers(5, 9))
    dents = rng.uniform(0.35, 0.7, 2 * n_star)
    jitter = rng.uniform(-0.3, 0.3, 3)
    sides = rng.uniform(0.3, 1.0, 4)

    def shape(r):
        if kind == "tri":
            a = turn + np.array([0, 2.1, 4.2]) + jitter
            return c + r * np.c_[np.cos(a), np.sin(a)], []
        if kind == "quad":
            a = turn + np.array([0, 1.57, 3.14, 4.71])
            return c + r * sides[:, None] * np.c_[np.cos(a), np.sin(a)], []
        a = turn + np.linspace(0, 2 * np.pi, 2 * n_star, endpoint=False)
        s = np.where(np.arange(2 * n_star) % 2 == 0, 1.0, dents)
        outer = c + r * s[:, None] * np.c_[np.cos(a), np.sin(a)]
        if kind == "holed":
            h = np.linspace(0, 2 * np.pi, 5, endpoint=False)[:4]
            return outer, [c + 0.2 * r * np.c_[np.cos(h), -np.sin(h)]]
        return outer, []

    for _ in range(25):
        o, holes = shape(r)
        if poly.contains(Polygon(o)):
            break
        r *= 0.6
    else:
        skip("no room for the target")
    target = planner.Target.from_polygon(fr.to_3d(o), holes=[fr.to_3d(h) for h in holes])
b = part.bounds
e = np.ptp(b, axis=0)
ws_kind = str(rng.choice(["random", "around", "box1.5", "near"], p=[0.55, 0.15, 0.15, 0.15]))
if ws_kind == "around":
    ws = planner.Workspace.around(part)
elif ws_kind == "box1.5":
    ws = planner.Workspace(b[0] - 1.5 * e, b[1] + 1.5 * e)
elif ws_kind == "near":
    c3 = target.centroid + target.normal * rng.uniform(0.05, 0.5) * ext
    half = rng.uniform(0.05, 0.4, 3) * ext
    ws = planner.Workspace(c3 - half, c3 + half)
else:
    ws = planner.Workspace(b[0] + rng.uniform(-1.5, 0.3, 3) * e, b[1] + rng.uniform(-0.3, 1.5, 3) * e)
out.update(ws=ws_kind, target_size=target.size)
t0 = time.perf_counter()
try:
    plan = planner.plan_visibility(part, target, ws, max_regions=10**7, budget=planner.Budget(seconds=budget))
except planner.VisplanError as exc:
    out.update(seconds=time.perf_counter() - t0, refused=f"{exc.kind}: {exc}")
    print(json.dumps(out)); sys.exit(0)
out["seconds"] = time.perf_counter() - t0
out["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
st = plan.stats
out.update(selection=next(iter(st["face_selection"].values())), regions=st["convex_regions"],
           uncertain=st["cells_uncertain"], visible_fraction=plan.visible_volume / ws.volume,
           restored=st["regions_restored"])
out.update(check_plan(plan, part, target, ws, rng, n_pts))
print(json.dumps(out))
"""

#: seconds a case's child is given beyond the plan's budget, for the oracle's check
CHECK_S = 600.0


def run_case(mesh: Path, seed: int, timeout: float, n_pts: int, move: float = -1.0, gaps: float = 0.0) -> dict:
    """One case in a child process: the arrangement of ``seed`` on ``mesh``, planned with a
    budget of ``timeout`` s, then checked; with ``move`` >= 0 the part is first turned by a
    random rotation and moved ``move`` × its largest extent in a random direction; with
    ``gaps`` > 0 that share of its triangles is left out (an open mesh)."""
    return run_child(CHILD, [str(mesh), str(seed), str(timeout), str(n_pts), str(move), str(gaps)],
                     timeout + CHECK_S, ROOT)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=130)
    ap.add_argument("--seed", type=int, default=1000, help="the first case's seed; case k has seed + k")
    ap.add_argument("--timeout", type=float, default=60.0, help="each plan's time budget (s)")
    ap.add_argument("--points", type=int, default=300, help="oracle viewpoints per case")
    ap.add_argument("--meshes", nargs="*", help="file names in tests/data/meshes (default: all but the counter)")
    ap.add_argument("--counter", action="store_true", help="take counter.unitsmm.STL in too")
    ap.add_argument("--move", type=float, default=-1.0,
                    help="turn each part by a random rotation and move it this many extents away (default: as given)")
    ap.add_argument("--gaps", type=float, default=0.0,
                    help="leave out this share of each part's triangles, so that it is an open mesh")
    args = ap.parse_args()
    names = args.meshes or sorted(p.name for p in MESHES.iterdir()
                                  if p.suffix.lower() in (".stl", ".obj", ".ply", ".step")
                                  and (args.counter or p.name != "counter.unitsmm.STL"))
    rows = []
    print(f"{'seed':>5} {'mesh':22} {'face':>5} {'target':6} {'workspace':9} {'s':>6} {'GiB':>5} "
          f"{'selection':13} {'regions':>7} {'unsure':>6} {'vis%':>6} {'oracle':>6} {'far':>4} verdict")
    for k in range(args.cases):
        seed = args.seed + k
        name = names[seed % len(names)]
        r = run_case(MESHES / name, seed, args.timeout, args.points, args.move, args.gaps)
        if "skipped" in r:
            print(f"{seed:5d} {name:22} skipped: {r['skipped']}", flush=True)
            continue
        r.update(mesh=name, seed=seed)
        r["ok"] = ("seconds" in r and "refused" not in r and r.get("uncertain") == 0
                   and r.get("far_disagree") == 0 and r["seconds"] <= LIMIT_S)
        rows.append(r)
        if "seconds" in r and "refused" not in r:
            print(f"{seed:5d} {name:22} {r['face']:5d} {r['kind']:6} {r['ws']:9} {r['seconds']:6.2f} "
                  f"{r['peak_rss_gib']:5.2f} {r['selection']:13} {r['regions']:7d} {r['uncertain']:6d} "
                  f"{100 * r['visible_fraction']:6.2f} {r['oracle_points']:6d} {r['far_disagree']:4d} "
                  f"{'PASS' if r['ok'] else 'FAIL'}", flush=True)
        else:
            why = r.get("refused") or r.get("error")
            print(f"{seed:5d} {name:22} {r.get('face', -1):5d} {r.get('kind', '?'):6} {r.get('ws', '?'):9} "
                  f"FAIL: {why}", flush=True)
    failed = [r for r in rows if not r["ok"]]
    print(f"\nfailures ({len(failed)}):")
    for r in failed:
        print("  ", json.dumps({k: r.get(k) for k in ("seed", "mesh", "face", "kind", "ws", "seconds", "refused",
                                                      "error", "uncertain", "far_disagree", "bad_points")}))
    restored = [r for r in rows if r.get("restored")]
    print(f"\nplans whose union lost regions, found and put back (stats regions_restored): {len(restored)}")
    for r in restored:
        print(f"   seed {r['seed']} {r['mesh']}: {r['restored']} regions")
    timed = sorted((r for r in rows if "seconds" in r and "refused" not in r), key=lambda r: -r["seconds"])
    print("\nslowest five:")
    for r in timed[:5]:
        print(f"  {r['seconds']:6.2f} s  seed {r['seed']} {r['mesh']} face {r['face']} {r['kind']} {r['ws']} "
              f"({r['regions']} regions)")
    print(f"\n{len(rows) - len(failed)} of {len(rows)} cases pass (exact, cells_uncertain 0, 0 far oracle "
          f"disagreements, <= {LIMIT_S:.0f} s): {'PASS' if not failed else 'FAIL'}")


if __name__ == "__main__":
    main()
