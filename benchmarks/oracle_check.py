"""What the sweeps (``bench_sweep.py``, ``bench_random.py``) share: the child process a case
runs in (:func:`run_child`), and the oracle's check of its plan (:func:`check_plan`).

Viewpoints are drawn uniformly in the workspace, kept when farther than 1e-3 × the
workspace diagonal in front of the target's plane and outside the part, and judged by the
independent oracle (``tests/oracle.py``) against the part's triangles in front of the
target plane. A disagreement counts when the viewpoint lies farther than 1e-3 × the
diagonal from the plan's region boundary (its visible and occluded meshes).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

import planner
from tests import oracle

#: distance (× the workspace diagonal) from the region's boundary past which a disagreement counts
FAR_REL = 1e-3


def check_plan(plan: planner.Plan, part: planner.Part, target: planner.Target, ws: planner.Workspace,
               rng: np.random.Generator, n_pts: int) -> dict[str, Any]:
    """The oracle's verdict on ``plan`` at up to ``n_pts`` viewpoints drawn with ``rng``:
    ``oracle_points``, ``truth_visible`` (how many the oracle finds seeing the whole target),
    ``far_disagree`` and ``false_visible`` (disagreements, and plan-visible points the oracle
    finds occluded, both farther than :data:`FAR_REL` × diagonal from the boundary) and up to
    three ``bad_points``."""
    pts = rng.uniform(ws.lo, ws.hi, size=(4 * n_pts, 3))
    pts = pts[(pts - target.polygon[0]) @ target.normal > FAR_REL * ws.diagonal]
    pts = pts[~oracle.inside_mesh(part.mesh, pts, closed=True)][:n_pts]
    if len(pts) == 0:
        return {"oracle_points": 0, "truth_visible": 0, "far_disagree": 0, "false_visible": 0, "bad_points": []}
    tris = np.asarray(part.mesh.triangles)
    tris = tris[((tris - target.polygon[0]) @ target.normal).max(axis=1) > 1e-6 * ws.diagonal]
    truth = oracle.sees_whole_target(pts, oracle.target_samples(target.polygon, target.holes), tris,
                                     target.normal, target.polygon[0],
                                     target_loops=[target.polygon, *target.holes])
    got = plan.contains(pts)

    def dist(mesh: trimesh.Trimesh) -> np.ndarray:
        if len(mesh.faces) == 0:
            return np.full(len(pts), np.inf)
        return np.abs(trimesh.proximity.signed_distance(mesh, pts))

    far = np.minimum(dist(plan.visible_region), dist(plan.occluded_region)) > FAR_REL * ws.diagonal
    bad = (got != truth) & far
    return {"oracle_points": int(len(pts)), "truth_visible": int(truth.sum()), "far_disagree": int(bad.sum()),
            "false_visible": int((got & ~truth & far).sum()), "bad_points": pts[bad][:3].tolist()}


def run_child(code: str, args: list[str], timeout: float, cwd: Path) -> dict[str, Any]:
    """Run ``code`` in a child interpreter (``python -c code *args`` in ``cwd``) and return
    the last JSON object it prints, with ``wall`` (seconds, the child's whole run); ``error``
    when it stops without one (its last line of stderr) or is still running after
    ``timeout`` seconds."""
    t0 = time.perf_counter()
    try:
        res = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                             timeout=timeout, cwd=cwd)
    except subprocess.TimeoutExpired:
        return {"error": f"no answer after {timeout:.0f} s", "wall": time.perf_counter() - t0}
    lines = [ln for ln in res.stdout.strip().splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        return {"error": (res.stderr.strip().splitlines() or ["no output"])[-1], "wall": time.perf_counter() - t0}
    out: dict[str, Any] = json.loads(lines[-1])
    out["wall"] = time.perf_counter() - t0
    return out
