"""Benchmark of issue 12's union stage: the k-means clustered union
(``planner.csg.union_nodes``) of every region, of the regions left once those inside
another are dropped, and the kd-tree union of ``planner.subdivide``, on the same occluded
regions, timed back to back in one run.

Cases: meshes of ``tests/data/meshes``, a small square target (a tenth of the part's
largest extent across, cut to the face) on each of the largest faces that have part of the
mesh in front of them, with two workspaces: ``Workspace.around(part)`` and a box
1.5 × the part's extents per axis, centred on it. Always ``counter.unitsmm.STL`` with a
10 mm square on the largest face facing down (normal z < -0.999), as
``benchmarks/bench_trees.py`` builds it.

Each case plans once; at the union stage the same regions are unioned three ways: *old*
(every region, k-means clustered, as before issue 12), *culled* (regions inside another
convex region dropped first, then clustered: the default now) and *cells* (dropped, then
the kd-tree cells of ``planner.subdivide`` on the worker processes). Printed per case:
regions, regions kept, the kd-tree's leaf cells, seconds of each (the union, then the
difference from the workspace that follows it: the resulting meshes' sizes matter
there), the ratios old / culled and old / cells, the triangles of each result, and whether
the volumes agree (relative 1e-6 of the workspace volume, the tests' tolerance). Then a
summary line.

    python benchmarks/bench_union.py [--quick] [--workers N]

Not a test: it prints figures; nothing is asserted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Polygon, box

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import planner  # noqa: E402
from planner import booleans, csg, pool, region, subdivide  # noqa: E402
from planner.polygon import plane_frame  # noqa: E402

MESHES = ROOT / "tests" / "data" / "meshes"
#: the meshes of the sweep (the counter is added on its own below)
SWEEP = ["angle_block.STL", "idler_riser.STL", "octagonal_pocket.stl", "featuretype.STL",
         "plate_holes.STL", "round.stl", "fandisk.obj", "busted.STL", "fixed_top.ply",
         "1002_tray_bottom.STL", "ADIS16480.STL"]
EQUAL_REL = 1e-6


def square_target(part: planner.Part, face: Any, side: float) -> planner.Target | None:
    """A square of side ``side`` (part units) about a point inside the face, cut to the
    face; None when nothing of it is left."""
    fr = plane_frame(face.normal, face.centroid)
    poly = Polygon(fr.to_2d(face.loops[0]), [fr.to_2d(h) for h in face.loops[1:]])
    if not poly.is_valid or poly.area <= 0:
        return None
    c = np.array(poly.representative_point().coords[0])
    sq = box(c[0] - side / 2, c[1] - side / 2, c[0] + side / 2, c[1] + side / 2)
    cut = sq.intersection(poly)
    if cut.geom_type == "MultiPolygon":
        cut = max(cut.geoms, key=lambda g: g.area)
    if cut.geom_type != "Polygon" or cut.area < 1e-3 * side * side:
        return None
    cut = cut.simplify(0)
    outer = np.asarray(cut.exterior.coords)[:-1]
    holes = [np.asarray(h.coords)[:-1] for h in cut.interiors]
    if Polygon(outer).exterior.is_ccw is False:
        outer = outer[::-1]
    holes = [h if not Polygon(h).exterior.is_ccw else h[::-1] for h in holes]
    try:
        return planner.Target.from_polygon(fr.to_3d(outer), holes=[fr.to_3d(h) for h in holes])
    except planner.VisplanError:
        return None


def recessed_faces(part: planner.Part, count: int) -> list[Any]:
    """The ``count`` largest faces with at least 1 % of the mesh's vertices more than
    1e-3 × the part's extent in front of them."""
    v = np.asarray(part.mesh.vertices)
    ext = float(np.ptp(part.bounds, axis=0).max())
    out = []
    for f in sorted(part.faces, key=lambda f: (-f.area, f.id)):
        if ((v - f.centroid) @ f.normal > 1e-3 * ext).mean() >= 0.01:
            out.append(f)
            if len(out) == count:
                break
    return out


def box_workspace(part: planner.Part, factor: float = 1.5) -> planner.Workspace:
    b = np.asarray(part.bounds)
    c, half = b.mean(axis=0), 0.5 * factor * np.ptp(b, axis=0)
    return planner.Workspace(c - half, c + half)


class Recorder:
    """Wraps ``subdivide.without_contained`` (called once, at the union stage, with every
    region of the plan): times the three unions of those regions back to back, and the
    difference from the workspace in front of the target after each; then lets the plan
    go on with the regions it was given."""

    def __init__(self, centre: np.ndarray, front_box: Any, workers: int | None) -> None:
        self.centre = centre
        self.front_box = front_box
        self.workers = workers
        self.row: dict[str, Any] | None = None

    def __call__(self, groups: Any, tol: float) -> Any:
        groups = [list(g) for g in groups]
        row: dict[str, Any] = {"regions": sum(len(g) for g in groups)}
        t0 = time.perf_counter()
        old = booleans.union([csg.union_nodes(g, self.centre) for g in groups if g])
        old.volume()
        row["old"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        kept = ORIGINAL(groups, tol)
        cull = time.perf_counter() - t0
        row["kept"] = sum(len(g) for g in kept)
        t0 = time.perf_counter()
        culled = booleans.union([csg.union_nodes(g, self.centre) for g in kept if g])
        culled.volume()
        row["culled"] = cull + time.perf_counter() - t0
        info: dict[str, Any] = {}
        t0 = time.perf_counter()
        cells = subdivide.subdivided_union(kept, workers=self.workers, stats=info)
        cells.volume()
        row["cells_s"] = cull + time.perf_counter() - t0
        row["cells"] = info.get("cells", 0)
        for key, m in (("old", old), ("culled", culled), ("cells_s", cells)):
            t0 = time.perf_counter()
            vis = self.front_box - (m ^ self.front_box)
            vis.volume()
            row[key + "_diff"] = time.perf_counter() - t0
            row[key + "_vol"] = m.volume()
            row[key + "_tri"] = m.num_tri()
        self.row = row
        return kept


ORIGINAL = subdivide.without_contained


def run_case(label: str, part: planner.Part, target: planner.Target, ws: planner.Workspace,
             workers: int | None) -> dict[str, Any] | None:
    front = np.vstack([planner.convex.box_halfspaces(ws.lo, ws.hi),
                       np.concatenate([-target.normal, [-target.offset]])])
    rec = Recorder(target.centroid, booleans.box_manifold(front, planner.region.PLANE_TOL * ws.diagonal), workers)
    subdivide.without_contained = rec  # type: ignore[assignment]
    try:
        t0 = time.perf_counter()
        planner.plan_visibility(part, target, workspace=ws, max_regions=40000, union="clustered")
        t_plan = time.perf_counter() - t0
    except planner.PlanError as exc:
        print(f"{label:44s} refused: {exc.kind}", flush=True)
        return None
    finally:
        subdivide.without_contained = ORIGINAL  # type: ignore[assignment]
    r = rec.row
    if r is None:
        print(f"{label:44s} no union stage (a windows plan), {t_plan:.1f} s", flush=True)
        return None
    r["label"] = label
    tot = {k: r[k] + r[k + "_diff"] for k in ("old", "culled", "cells_s")}
    r["total"] = tot
    r["equal"] = all(abs(r[k + "_vol"] - r["old_vol"]) <= EQUAL_REL * ws.volume for k in ("culled", "cells_s"))
    r["rel"] = max(abs(r[k + "_vol"] - r["old_vol"]) for k in ("culled", "cells_s")) / ws.volume
    print(f"{label:44s} {r['regions']:6d} {r['kept']:6d} {r['cells']:6d} {tot['old']:8.2f} {tot['culled']:8.2f} "
          f"{tot['cells_s']:8.2f} {tot['old'] / max(tot['culled'], 1e-9):6.2f} {tot['old'] / max(tot['cells_s'], 1e-9):6.2f} "
          f"{r['old_tri']:7d} {r['culled_tri']:7d} {r['cells_s_tri']:7d} "
          f"{'yes' if r['equal'] else 'NO'} ({r['rel']:.1e})", flush=True)
    return r


def counter_target(part: planner.Part) -> planner.Target:
    floor = max((f for f in part.faces if f.normal[2] < -0.999), key=lambda f: f.area)
    fr = plane_frame(floor.normal, floor.centroid)
    poly = Polygon(fr.to_2d(floor.loops[0]), [fr.to_2d(h) for h in floor.loops[1:]])
    c = np.array(poly.centroid.coords[0])
    sq = np.array([[-5, -5], [5, -5], [5, 5], [-5, 5]], float) + c
    return planner.Target.from_polygon(fr.to_3d(sq))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer meshes and faces")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    ap.add_argument("--faces", type=int, default=2, help="target faces per mesh")
    ap.add_argument("--meshes", nargs="*", default=None, help="mesh file names (default: the sweep)")
    ap.add_argument("--no-counter", action="store_true")
    args = ap.parse_args()
    names = args.meshes if args.meshes is not None else (SWEEP[:5] if args.quick else SWEEP)
    print(f"workers for the cells: {args.workers or pool.available_cores()}. Seconds are union + the "
          "difference from the workspace after it. old: k-means clustered union of every region; culled: "
          "regions inside another dropped, then clustered; cells: dropped, then the kd-tree cells; "
          "r.c / r.k: old / culled and old / cells; tri: triangles of each union")
    print(f"{'case':44s} {'region':>6s} {'kept':>6s} {'cells':>6s} {'old':>8s} {'culled':>8s} {'cells':>8s} "
          f"{'r.c':>6s} {'r.k':>6s} {'tri.o':>7s} {'tri.c':>7s} {'tri.k':>7s} equal (max diff / ws volume)")
    rows = []
    for name in names:
        part = planner.load_part(MESHES / name)
        ext = float(np.ptp(part.bounds, axis=0).max())
        for face in recessed_faces(part, 1 if args.quick else args.faces):
            target = square_target(part, face, 0.1 * ext)
            if target is None:
                continue
            for wname, ws in (("around", planner.Workspace.around(part)), ("box1.5", box_workspace(part))):
                r = run_case(f"{name} face {face.id} {wname}", part, target, ws, args.workers)
                if r is not None:
                    rows.append(r)
    if not args.no_counter:
        part = planner.load_part(MESHES / "counter.unitsmm.STL")
        target = counter_target(part)
        for wname, ws in (("around", planner.Workspace.around(part)), ("box1.5", box_workspace(part))):
            r = run_case(f"counter.unitsmm.STL floor 10 mm {wname}", part, target, ws, args.workers)
            if r is not None:
                rows.append(r)
    if rows:
        tot = {k: sum(r["total"][k] for r in rows) for k in ("old", "culled", "cells_s")}
        slow_c = [r["label"] for r in rows if r["total"]["culled"] > r["total"]["old"]]
        slow_k = [r["label"] for r in rows if r["total"]["cells_s"] > r["total"]["old"]]
        print(f"summary: {len(rows)} cases, volumes equal in {sum(r['equal'] for r in rows)}; in all "
              f"old {tot['old']:.2f} s, culled {tot['culled']:.2f} s (ratio {tot['old'] / max(tot['culled'], 1e-9):.2f}), "
              f"cells {tot['cells_s']:.2f} s (ratio {tot['old'] / max(tot['cells_s'], 1e-9):.2f}); "
              f"culled slower than old in {len(slow_c)} {slow_c}; cells slower in {len(slow_k)} {slow_k}")


if __name__ == "__main__":
    main()
