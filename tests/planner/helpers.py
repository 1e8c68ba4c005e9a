"""Helpers the planner tests share (plain functions). Import them as
``from tests.planner.helpers import oracle_sees``."""

from __future__ import annotations

from collections.abc import Sequence

import manifold3d
import numpy as np
import trimesh

import planner
from tests import oracle


def oracle_sees(parts: planner.Part | Sequence[planner.Part], target: planner.Target,
                points: np.ndarray) -> np.ndarray:
    """The independent oracle's answer (``tests/oracle.py``): (n,) bool, True where a point
    sees the whole of ``target`` past the triangles of ``parts`` (one part or several)."""
    parts = [parts] if isinstance(parts, planner.Part) else list(parts)
    triangles = np.vstack([np.asarray(p.mesh.triangles) for p in parts])
    samples = oracle.target_samples(target.polygon, target.holes)
    return oracle.sees_whole_target(points, samples, triangles, target.normal, target.polygon[0],
                                    target_loops=[target.polygon, *target.holes])


def manifold_mesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    """A manifold3d solid as a trimesh mesh (double precision)."""
    g = m.to_mesh64()
    return trimesh.Trimesh(np.asarray(g.vert_properties)[:, :3], np.asarray(g.tri_verts, dtype=np.int64))
