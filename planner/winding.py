"""The generalised winding number of a closed mesh: the exact inside test for solids.

Used where a solid is removed whole from a viewing region (:meth:`planner.plan.Plan.contains`)
and to tell which component a point is in (:mod:`planner.viewpoints`).
"""

from __future__ import annotations

import numpy as np
import trimesh


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number (n,) of a closed mesh at points (n, 3), float64
    (van Oosterom–Strackee solid angles / 4π): about 1 inside, 0 outside (exactly 0 outside
    the mesh's bounding box). Points go in chunks of about 2^20 / triangles, which bounds
    the temporary arrays."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    out = np.zeros(len(pts))
    if len(tri) == 0:
        return out
    lo, hi = tri.reshape(-1, 3).min(axis=0), tri.reshape(-1, 3).max(axis=0)
    idx = np.flatnonzero(((pts >= lo) & (pts <= hi)).all(axis=1))
    chunk = max(1, (1 << 20) // len(tri))
    for s in range(0, len(idx), chunk):
        q = pts[idx[s : s + chunk]]
        a = tri[None, :, 0, :] - q[:, None, :]
        b = tri[None, :, 1, :] - q[:, None, :]
        c = tri[None, :, 2, :] - q[:, None, :]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc
               + np.einsum("ijk,ijk->ij", b, c) * la + np.einsum("ijk,ijk->ij", c, a) * lb)
        out[idx[s : s + chunk]] = (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)
    return out
