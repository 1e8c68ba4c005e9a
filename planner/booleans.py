"""manifold3d glue: convex hulls, unions (clustered by neighbourhood), conversions to trimesh.

Everything here works on manifold3d solids and point arrays; the CSG nodes that build them
are in :mod:`planner.csg`.
"""

from __future__ import annotations

import warnings

import manifold3d
import numpy as np
import trimesh
from scipy.cluster.vq import kmeans2

from planner.convex import polytope_vertices


def manifold_hull(vertices: np.ndarray) -> manifold3d.Manifold:
    """The convex hull of vertices (k, 3) as a manifold3d solid."""
    return manifold3d.Manifold.hull_points(np.ascontiguousarray(vertices, dtype=np.float64))


def to_trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    """The solid as a trimesh mesh (float64 vertices, part units; empty when it is)."""
    mesh = m.to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    if len(f) == 0:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    return trimesh.Trimesh(v, f, process=False)


def union(parts: list[manifold3d.Manifold]) -> manifold3d.Manifold:
    """The union of the solids in one batch (empty for none)."""
    if not parts:
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


#: average number of regions per group in :func:`union_local`
UNION_GROUP = 7


def union_local(solids: list[manifold3d.Manifold], anchors: np.ndarray) -> manifold3d.Manifold:
    """The union of the solids, neighbours first: they are clustered (k-means, a fixed
    seed) by their ``anchors`` (n, 3), one point of each (:func:`planner.csg.union_nodes`
    takes the point where a region leaves its occluder), in groups of about
    :data:`UNION_GROUP`; each group is unioned, then groups of groups (and so on while more
    than :data:`TOP_GROUPS` are left), then all. On the counter this takes 9-11 s against
    23 s for one flat union, which pairs far-apart regions whose union is needlessly
    complex."""
    if len(solids) <= 2 * UNION_GROUP:
        return union(solids)
    groups, centres = clustered(solids, anchors, len(solids) // UNION_GROUP)
    if len(groups) > 4 * UNION_GROUP:
        groups, centres = clustered(groups, centres, len(groups) // (2 * UNION_GROUP))
    while TOP_GROUPS is not None and len(groups) > TOP_GROUPS:
        # and on up, about five neighbouring groups at a time, until the last batch is small
        groups, centres = clustered(groups, centres, max(2, len(groups) // 5))
    return union(groups)


#: evaluate each cluster's union at once (:func:`clustered`) rather than leave manifold3d one
#: lazy tree of every cluster: it rebalances such a tree and pairs far-apart clusters'
#: operands (the counter's union 18-19 s lazy against 14-15 s level by level, volumes equal
#: to 3e-14)
EAGER_CLUSTERS = True
#: most groups joined in the last batch of :func:`union_local` (None: two levels of groups,
#: then one batch of all, as before): on the counter the last batch of 28 groups took
#: 5.6-7.9 s, against 3.9-5.3 s for another level of groups of about five first
TOP_GROUPS: int | None = UNION_GROUP


def clustered(solids: list[manifold3d.Manifold], points: np.ndarray,
              k: int) -> tuple[list[manifold3d.Manifold], np.ndarray]:
    """Union the solids in ``k`` k-means clusters of their points (n, 3); returns the unions
    and the cluster centres."""
    with warnings.catch_warnings():
        # an empty cluster (few points, as in the upper levels) is only skipped below
        warnings.filterwarnings("ignore", "One of the clusters is empty", UserWarning)
        centres, label = kmeans2(points, k, seed=1, minit="++")
    out, kept = [], []
    for j in range(k):
        members = np.flatnonzero(label == j)
        if len(members):
            m = union([solids[i] for i in members])
            if EAGER_CLUSTERS:
                m.num_tri()  # evaluated now (see EAGER_CLUSTERS)
            out.append(m)
            kept.append(j)
    return out, centres[kept]


def concatenate(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """The meshes with faces, concatenated (an empty mesh for none)."""
    meshes = [m for m in meshes if len(m.faces)]
    if len(meshes) == 1:
        return meshes[0]
    if not meshes:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    out = trimesh.util.concatenate(meshes)
    assert isinstance(out, trimesh.Trimesh)  # triangle meshes concatenate to one
    return out


def box_manifold(rows: np.ndarray, tol: float) -> manifold3d.Manifold:
    """The bounded convex set of half-spaces ``rows`` (q, 4) as a solid (empty when it is)."""
    verts = polytope_vertices(rows, tol)
    if verts is None:
        return manifold3d.Manifold()
    return manifold_hull(verts)


def solid_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold | None:
    """The closed mesh as a manifold3d solid, or None when manifold3d refuses it."""
    try:
        m = manifold3d.Manifold(manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(mesh.vertices, dtype=np.float64),
            tri_verts=np.ascontiguousarray(mesh.faces, dtype=np.uint64)))
    except Exception:  # noqa: BLE001 - manifold3d raises plain RuntimeError variants
        return None
    if m.status() != manifold3d.Error.NoError or m.is_empty():
        return None
    return m
