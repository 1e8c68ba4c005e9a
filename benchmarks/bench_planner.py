"""Benchmark: exact planning time against triangle count on real parts, and against a
generate-and-test baseline on the same scene and workspace.

The baseline is what one would do without visplan: a grid of candidate viewpoints in the
workspace, each tested by casting rays (Embree, through trimesh) to samples of the target.
For each scene the script prints the planner's time, the baseline's time at the given grid
spacing, their ratio, and how often the baseline's verdict differs from the planner's on
the grid points (the baseline misses occluders thinner than its target sampling).

    python benchmarks/bench_planner.py [--spacing 0.02] [--parts a.stl b.stl ...]

Not a test: it prints figures; nothing is asserted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import trimesh

import planner
from planner import scenes

MESHES = Path(__file__).resolve().parent.parent / "tests" / "data" / "meshes"
DEFAULT_PARTS = ["angle_block.STL", "octagonal_pocket.stl", "round.stl", "busted.STL", "idler_riser.STL"]


def pick_target(part: planner.Part) -> planner.Target:
    """A stable, small target: the smallest-area upward face among the larger half below the
    top (pocket floors, steps), else the largest face."""
    top = part.bounds[1][2]
    up = [f for f in part.faces if f.normal[2] > 0.99 and f.centroid[2] < top - 1e-6 * part.scale
          and len(f.loops) == 1]
    if up:
        up.sort(key=lambda f: -f.area)
        face = up[0]
    else:
        face = max(part.faces, key=lambda f: f.area)
    return planner.Target.from_face(part, face.id)


def target_samples(target: planner.Target, per_edge: int = 6) -> np.ndarray:
    """Vertices, edge points and piece centres of the target, nudged off its plane."""
    pts = []
    for loop in [target.polygon, *target.holes]:
        nxt = np.roll(loop, -1, axis=0)
        for s in np.linspace(0.0, 1.0, per_edge, endpoint=False):
            pts.append(loop + s * (nxt - loop))
    pts.append(np.array([p.mean(axis=0) for p in target.pieces]))
    return np.vstack(pts) + target.normal * 1e-6 * target.size


def baseline(mesh: trimesh.Trimesh, target: planner.Target, ws: planner.Workspace,
             spacing: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Generate-and-test: grid viewpoints (k, 3) in front of the target, visible flags (k,),
    and the wall time (s)."""
    t0 = time.perf_counter()
    step = spacing * ws.diagonal
    axes = [np.arange(lo + step / 2, hi, step) for lo, hi in zip(ws.lo, ws.hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid = grid[(grid - target.polygon[0]) @ target.normal > 1e-9 * ws.diagonal]
    samples = target_samples(target)
    inter = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh)
    visible = np.ones(len(grid), dtype=bool)
    for s in samples:
        d = grid - s
        dist = np.linalg.norm(d, axis=1)
        hit_any = inter.intersects_first(np.repeat(s[None], len(grid), axis=0), d / dist[:, None])
        blocked = hit_any >= 0
        if blocked.any():
            loc, idx, _ = inter.intersects_location(
                np.repeat(s[None], int(blocked.sum()), axis=0), (d / dist[:, None])[blocked],
                multiple_hits=False)
            far = np.linalg.norm(loc - s, axis=1) < dist[blocked][idx] - 1e-9 * ws.diagonal
            visible[np.flatnonzero(blocked)[idx[far]]] = False
    return grid, visible, time.perf_counter() - t0


def run(name: str, part: planner.Part, target: planner.Target, ws: planner.Workspace, spacing: float) -> None:
    t0 = time.perf_counter()
    try:
        plan = planner.plan_visibility(part, target, ws)
    except planner.VisplanError as exc:
        print(f"{name:<24} {len(part.mesh.faces):>8} {'refused: ' + exc.kind}")
        return
    t_plan = time.perf_counter() - t0
    grid, vis, t_base = baseline(part.mesh, target, ws, spacing)
    exact = plan.contains(grid)
    disagree = int(np.count_nonzero(exact != vis))
    print(f"{name:<24} {len(part.mesh.faces):>8} {plan.stats['convex_regions']:>8} {t_plan:>9.2f} "
          f"{len(grid):>9} {t_base:>9.2f} {t_base / t_plan:>7.2f} {disagree:>9}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing", type=float, default=0.02,
                    help="baseline grid spacing as a fraction of the workspace diagonal")
    ap.add_argument("--parts", nargs="*", default=DEFAULT_PARTS)
    args = ap.parse_args()
    print(f"baseline grid spacing: {args.spacing:g} x workspace diagonal")
    print(f"{'scene':<24} {'tris':>8} {'regions':>8} {'plan_s':>9} {'grid_pts':>9} {'base_s':>9} "
          f"{'ratio':>7} {'disagree':>9}")
    part, target, ws = scenes.figure9()
    run("figure9", part, target, ws, args.spacing)
    for name in args.parts:
        part = planner.load_part(MESHES / name)
        run(name, part, pick_target(part), planner.Workspace.around(part), args.spacing)


if __name__ == "__main__":
    main()
