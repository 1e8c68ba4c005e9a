"""Benchmark of the cell refinement's dependence on its random probes (issue 12): the counter's
small target on its 2nd largest recessed face (face 169, ``bench_counter.small_target`` rank 1,
workspace 1.5 x the extents around the part), planned with the refinement's probes drawn from
other seeds (``planner.cells.label_refined`` gives round ``r`` seed ``r``; here rounds after the
first get ``r + offset``), and optionally more rounds or probes per round.

    python benchmarks/bench_refine.py [--offsets 0 100 200 300] [--rounds 8] [--probes 48]

Printed per seed offset: wall seconds, the "difference" stage (the first difference and the
labelling), the rounds and faces the refinement added, ``cells_uncertain``, the visible volume,
and, where it differs by more than 1e-9 from the first offset's plan's, the volume of the two viewing regions' symmetric
difference (manifold3d) with the independent oracle's verdict (``tests/oracle.py``) on points
sampled in its pieces: how many are visible, and how many of those each plan contains. Exact
labels give one visible volume for every seed. Not a test: nothing is asserted.

With the occluded regions clipped to the workspace itself (before ``PlanContext.reach``),
offset 100 left a cell unsure after 8 rounds (visible volume 0) and, given 24 rounds, a
3,261 mm^3 sheet counted visible; now every offset needs 0 rounds and gives one volume.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_counter import MESH, small_target  # noqa: E402

import planner  # noqa: E402
from planner import cells  # noqa: E402
from tests import oracle  # noqa: E402


def _solid(plan: planner.Plan) -> mf.Manifold:
    """The plan's viewing region as a manifold3d solid (its components' meshes)."""
    out = mf.Manifold()
    for c in plan.components:
        m = c.mesh
        out = out + mf.Manifold(mf.Mesh(vert_properties=np.asarray(m.vertices, dtype=np.float32),
                                        tri_verts=np.asarray(m.faces, dtype=np.uint32)))
    return out


def _pieces_check(a: planner.Plan, b: planner.Plan, part: planner.Part, target: planner.Target,
                  per_piece: int = 20) -> str:
    """The symmetric difference of the two viewing regions, and the oracle on its pieces."""
    sa, sb = _solid(a), _solid(b)
    samples = oracle.target_samples(target.polygon, target.holes)
    tris = np.asarray(part.mesh.triangles)
    words = []
    for name, d in (("only first", sa - sb), ("only this", sb - sa)):
        pieces = sorted(d.decompose(), key=lambda m: -m.volume())
        pts = []
        for pc in pieces[:10]:
            mesh = pc.to_mesh()
            tm = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts), process=False)
            got = trimesh.sample.volume_mesh(tm, 50 * per_piece)[:per_piece]
            if len(got):
                pts.append(got)
        text = f"{name} {d.volume():.4g} ({len(pieces)} pieces)"
        if pts:
            q = np.vstack(pts)
            seen = oracle.sees_whole_target(q, samples, tris, target.normal, target.polygon[0],
                                            target_loops=[target.polygon, *target.holes])
            text += (f": oracle visible {int(seen.sum())} of {len(q)}; first plan holds {int(a.contains(q).sum())}, "
                     f"this one {int(b.contains(q).sum())}")
        words.append(text)
    return "; ".join(words)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--offsets", type=int, nargs="*", default=[0, 100, 200, 300])
    ap.add_argument("--rounds", type=int, default=cells.REFINE_ROUNDS)
    ap.add_argument("--probes", type=int, default=cells.REFINE_PROBES)
    ap.add_argument("--rank", type=int, default=1, help="recessed-face rank (bench_counter)")
    args = ap.parse_args()
    part = planner.load_part(MESH)
    b = np.asarray(part.bounds)
    e = np.ptp(b, axis=0)
    ws = planner.Workspace(b[0] - 1.5 * e, b[1] + 1.5 * e)
    fid, target = small_target(part, args.rank)
    cells.REFINE_ROUNDS, cells.REFINE_PROBES = args.rounds, args.probes
    label_cells = cells.label_cells
    print(f"counter face {fid}; refinement: up to {args.rounds} rounds, {args.probes} probes per round")
    first = None
    for off in args.offsets:
        def offset_seed(*a, seed=0, _off=off, **k):  # round 0 keeps seed 0
            return label_cells(*a, seed=seed + (_off if seed else 0), **k)

        cells.label_cells = offset_seed
        try:
            t0 = time.perf_counter()
            plan = planner.plan_visibility(part, target, ws, budget=planner.Budget(seconds=900))
            wall = time.perf_counter() - t0
        finally:
            cells.label_cells = label_cells
        ref = plan.stats["cells_refined"]
        line = (f"offset {off:>4}: {wall:6.1f} s (difference {plan.stats['timings_s']['difference']:5.1f} s), "
                f"{ref['rounds']} rounds, {ref['faces_added']} faces, unsure {plan.stats['cells_uncertain']}, "
                f"fallback {plan.stats['silhouette_fallback']}, visible volume {plan.visible_volume:.10g}")
        if first is None:
            first = plan
        elif abs(plan.visible_volume - first.visible_volume) > 1e-9 * first.visible_volume:
            line += "\n    " + _pieces_check(first, plan, part, target)
        print(line, flush=True)


if __name__ == "__main__":
    main()
