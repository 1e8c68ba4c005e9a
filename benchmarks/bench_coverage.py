"""Coverage benchmark (issue 17): the exact cover beside the peers' sampled-viewpoint cover.

For each scene it prints the exact coverage (``planner.plan_coverage``: time, views, set
cover status, unseen targets) and, in the same run, the baseline public peers use:
viewpoints on a grid over the workspace, each aimed at the centre of all the targets'
vertices, visibility by rays (segments to target samples against the part's triangles, the
oracle's sampled test in ``tests/oracle.py``, no exact witnesses) and every target in the
image, then the same exact set cover over the sampled columns. For the baseline it prints
the views, the time, and whether it misses a cover that exists: a target the exact method
sees but no grid point does, or more views than the exact optimum.

Scenes: Figure 9 with five seeable targets (the cube's top, a quadrant of it, three outer
wall patches) and two that cannot be seen; a box with a target on each face (optimum 2);
angle_block.STL with its 10 and 30 largest faces (workspace 12 x the part).

    python benchmarks/bench_coverage.py [--grids 4,8,12] [--skip-30]

Measured (2 shared cores under load 15): Figure 9, 2 views optimal in 1.5 s, the grids
(4^3, 8^3, 12^3) see 2, 5, 5 of the 5 seeable targets with 1, 3, 3 views; the box, 2 views
everywhere; angle_block 10 faces, 3 views in 30 s against 4 sampled; 30 faces, 4 views in
180 s (regions 95 s, arrangement of 355 cells 52 s, viewpoints 33 s) against 4 views seeing
26 of 30 (4^3), then 5 views (8^3, 12^3). The baseline missed an existing cover in 9 of 12 runs.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # tests/ is a package: from tests import oracle

import planner  # noqa: E402
from planner import scenes  # noqa: E402
from planner.coverage import set_constraints, set_cover  # noqa: E402
from tests import oracle  # noqa: E402


def _face(part: planner.Part, normal: tuple[float, float, float], centroid: tuple[float, float, float]) -> int:
    n, c = np.array(normal, float), np.array(centroid, float)
    return min(part.faces, key=lambda f: np.linalg.norm(f.centroid - c) + 1e3 * (f.normal @ n < 0.999)).id


def figure9_scene() -> tuple[planner.Part, list, planner.Workspace]:
    part, _, ws = scenes.figure9()
    targets = [
        scenes.figure9_target_face(part),
        np.array([[40, 30, 24.999], [50, 30, 24.999], [50, 40, 24.999], [40, 40, 24.999]], float),
        np.array([[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]], float),
        np.array([[0, 60, 20], [0, 40, 20], [0, 40, 40], [0, 60, 40]], float),
        np.array([[40, 0, 20], [60, 0, 20], [60, 0, 40], [40, 0, 40]], float),
        _face(part, (0, 0, 1), (50, 50.5, 5)),
        _face(part, (0, 0, -1), (50, 50, 0)),
    ]
    return part, targets, ws


def box_scene() -> tuple[planner.Part, list, planner.Workspace]:
    part = planner.load_part(trimesh.creation.box(extents=(40.0, 40.0, 40.0)), units="mm", name="box")
    ids = [_face(part, n, 20 * np.array(n, float)) for n in
           [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]]
    return part, ids, planner.Workspace([-300, -300, -300], [300, 300, 300])


def real_scene(n: int) -> tuple[planner.Part, list, planner.Workspace]:
    part = planner.load_part(ROOT / "tests/data/meshes/angle_block.STL")
    ids = [f.id for f in sorted(part.faces, key=lambda f: (-f.area, f.id))[:n]]
    return part, ids, planner.Workspace.around(part, factor=12)


def baseline(cov: planner.Coverage, grid: int) -> dict:
    """The sampled-viewpoint cover on a ``grid``^3 lattice of the workspace."""
    t0 = time.perf_counter()
    ws = cov.workspace
    axes = [np.linspace(a, b, grid + 2)[1:-1] for a, b in zip(ws.lo, ws.hi)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    v = np.vstack([np.vstack([t.polygon, *t.holes]) for t in cov.targets])
    aim = 0.5 * (v.min(axis=0) + v.max(axis=0))
    tris = np.asarray(cov.part.mesh.triangles)
    seen = np.zeros((len(P), len(cov.targets)), dtype=bool)
    for j, t in enumerate(cov.targets):
        samples = oracle.target_samples(t.polygon, t.holes, density=12)
        d = np.linalg.norm(P - t.centroid, axis=1)
        ok = (d >= t.size) & (d <= ws.diagonal)
        idx = np.flatnonzero(ok)
        if len(idx):
            ok[idx] = oracle.sees_whole_target(P[idx], samples, tris, t.normal, t.polygon[0])
        ev = set_constraints([t], cov.camera, cov.constraints, P, aim, cov.roll)
        for e in ev.values():
            ok &= e["satisfied"][:, 0]
        seen[:, j] = ok
    cols = [list(np.flatnonzero(row)) for row in seen if row.any()]
    chosen, info = set_cover(cols, len(cov.targets))
    exact_seen = {j for vw in cov.views for j in vw.targets}
    base_seen = {int(j) for c in cols for j in c}
    return {"grid": grid, "samples": len(P), "time_s": time.perf_counter() - t0, "views": len(chosen),
            "status": info["status"], "targets_seen": len(base_seen),
            "missed_targets": sorted(exact_seen - base_seen),
            "misses_cover": bool(exact_seen - base_seen) or len(chosen) > len(cov.views)}


def run(name: str, scene: tuple, grids: list[int]) -> list[dict]:
    part, targets, ws = scene
    t0 = time.perf_counter()
    cov = planner.plan_coverage(part, targets, ws)
    dt = time.perf_counter() - t0
    tm = cov.stats["timings_s"]
    print(f"\n{name}: {len(targets)} targets, {len(part.mesh.faces)} triangles")
    print(f"  exact   : {len(cov.views)} views, {cov.status}, {len(cov.unseen)} unseen "
          f"({', '.join(f't{u.target} {u.reason}' for u in cov.unseen) or '-'}); {dt:.1f} s "
          f"(regions {tm['regions']:.1f}, arrangement {tm['arrangement']:.1f} [{cov.stats['cells']} cells], "
          f"viewpoints {tm['viewpoints']:.1f} [{cov.stats['sets_searched']} sets], "
          f"set cover {tm['set_cover']:.3f})")
    rows = []
    for g in grids:
        b = baseline(cov, g)
        rows.append(b)
        print(f"  sampled {g:>3}^3: {b['views']} views, {b['targets_seen']} targets seen, "
              f"{b['time_s']:.1f} s; misses a cover: {'yes' if b['misses_cover'] else 'no'}"
              + (f" (targets {b['missed_targets']} unseen)" if b["missed_targets"] else ""))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="4,8,12", help="baseline grid sizes per axis")
    ap.add_argument("--skip-30", action="store_true", help="leave out the 30-target case")
    args = ap.parse_args()
    grids = [int(g) for g in args.grids.split(",")]
    rows = []
    rows += run("figure9", figure9_scene(), grids)
    rows += run("box, six faces", box_scene(), grids)
    rows += run("angle_block, 10 faces", real_scene(10), grids)
    if not args.skip_30:
        rows += run("angle_block, 30 faces", real_scene(30), grids)
    missed = sum(r["misses_cover"] for r in rows)
    print(f"\nbaseline missed a cover that exists in {missed} of {len(rows)} runs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
