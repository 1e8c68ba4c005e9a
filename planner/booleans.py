"""manifold3d glue: convex hulls, unions (clustered by neighbourhood), conversions to trimesh.

Everything here works on manifold3d solids and point arrays; the CSG nodes that build them
are in :mod:`planner.csg`.
"""

from __future__ import annotations

import warnings
from concurrent.futures import Executor
from typing import Any, Callable, Sequence

import manifold3d
import numpy as np
import trimesh
from scipy.cluster.vq import kmeans2

from planner.convex import polytope_vertices
from planner.sheets import split_sheets


def manifold_hull(vertices: np.ndarray) -> manifold3d.Manifold:
    """The convex hull of vertices (k, 3) as a manifold3d solid."""
    return manifold3d.Manifold.hull_points(np.ascontiguousarray(vertices, dtype=np.float64))


def to_trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    """The solid as a trimesh mesh (float64 vertices, part units; empty when it is), every
    edge shared by exactly two triangles (:func:`split_sheets`)."""
    mesh = m.to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    if len(f) == 0:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    v, f = split_sheets(v, f)
    return trimesh.Trimesh(v, f, process=False)


def union(parts: list[manifold3d.Manifold]) -> manifold3d.Manifold:
    """The union of the solids in one batch (empty for none)."""
    if not parts:
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


#: average number of regions per group in :func:`union_local`
UNION_GROUP = 7


def union_local(solids: Sequence[Any], anchors: np.ndarray, runner: Executor | None = None,
                check: Callable[[], None] | None = None) -> manifold3d.Manifold:
    """The union of the solids, neighbours first: they are clustered (k-means, a fixed
    seed) by their ``anchors`` (n, 3), one point of each (:func:`planner.csg.union_nodes`
    takes the point where a region leaves its occluder), in groups of about
    :data:`UNION_GROUP`; each group is unioned, then groups of groups (and so on while more
    than :data:`TOP_GROUPS` are left), then all (:func:`union_levels`). On the counter this
    takes 9-11 s against 23 s for one flat union, which pairs far-apart regions whose union
    is needlessly complex.

    A solid is a manifold3d solid or anything with a ``manifold()`` method (a
    ``planner.csg.Node``). With ``runner`` (a process pool; the solids then picklable) the
    groups of each level are unioned on its processes, level by level (:func:`_union_groups`,
    :func:`_union_meshes`), and only the last batch here: the same groups and the same
    booleans, so the same solid, unless manifold3d tidies a mesh it is handed on (see
    :func:`from_arrays`); then the union is made again here.

    ``check()`` (a plan's budget: it raises to stop) is called before each solid is made
    and each group's union here, and as each task's result comes in from ``runner``; it
    changes nothing else."""
    if len(solids) <= 2 * UNION_GROUP:
        return union([_solid(s, check) for s in solids])
    levels = union_levels(anchors)
    if runner is not None and len(levels) >= 2:
        try:
            return _union_on(runner, solids, levels, check)
        except TidiedMesh:
            pass
    tick = check if check is not None else _no_check
    items: list[manifold3d.Manifold] = []
    for s in solids:
        tick()
        items.append(_solid(s, check))
    for level in levels:
        joined = []
        for idx in level:
            tick()
            joined.append(_eager(union([items[i] for i in idx])))
        items = joined
    tick()
    return union(items)


def _no_check() -> None:
    """The check of a union that has no budget."""


def union_levels(anchors: np.ndarray) -> list[list[np.ndarray]]:
    """The groups :func:`union_local` joins: ``levels[0]`` lists each first-level group's
    indices into the solids (k-means of ``anchors`` (n, 3) into n / :data:`UNION_GROUP`
    clusters), ``levels[i]`` each group's indices into the groups of ``levels[i - 1]``
    (clusters of their centres); the groups of the last level are joined in one batch."""
    members, centres = _kmeans_groups(anchors, len(anchors) // UNION_GROUP)
    levels = [members]
    if len(members) > 4 * UNION_GROUP:
        members, centres = _kmeans_groups(centres, len(members) // (2 * UNION_GROUP))
        levels.append(members)
    while TOP_GROUPS is not None and len(members) > TOP_GROUPS:
        # and on up, about five neighbouring groups at a time, until the last batch is small
        members, centres = _kmeans_groups(centres, max(2, len(members) // 5))
        levels.append(members)
    return levels


def _kmeans_groups(points: np.ndarray, k: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The non-empty clusters of ``k``-means of ``points`` (n, 3), as index arrays in cluster
    order, and their centres."""
    with warnings.catch_warnings():
        # an empty cluster (few points, as in the upper levels) is only skipped below
        warnings.filterwarnings("ignore", "One of the clusters is empty", UserWarning)
        centres, label = kmeans2(points, k, seed=1, minit="++")
    groups = [np.flatnonzero(label == j) for j in range(k)]
    kept = [j for j, g in enumerate(groups) if len(g)]
    return [groups[j] for j in kept], centres[kept]


#: evaluate each cluster's union at once rather than leave manifold3d one lazy tree of every
#: cluster: it rebalances such a tree and pairs far-apart clusters' operands (the counter's
#: union 18-19 s lazy against 14-15 s level by level, volumes equal to 3e-14)
EAGER_CLUSTERS = True
#: most groups joined in the last batch of :func:`union_local` (None: two levels of groups,
#: then one batch of all, as before): on the counter the last batch of 28 groups took
#: 5.6-7.9 s, against 3.9-5.3 s for another level of groups of about five first
TOP_GROUPS: int | None = UNION_GROUP


def _solid(s: Any, check: Callable[[], None] | None = None) -> manifold3d.Manifold:
    return s if isinstance(s, manifold3d.Manifold) else s.manifold(check)


def _eager(m: manifold3d.Manifold) -> manifold3d.Manifold:
    if EAGER_CLUSTERS:
        m.num_tri()  # evaluated now (see EAGER_CLUSTERS)
    return m


#: a solid's mesh in transit between processes: vertices (n, 3) float64, triangles (m, 3)
#: uint64, the solid's volume (cubic part units) and its genus
MeshArrays = tuple[np.ndarray, np.ndarray, float, int]
#: largest relative change of volume allowed when a solid is read back (:func:`from_arrays`)
READ_BACK_VOLUME = 1e-9


class TidiedMesh(ValueError):
    """manifold3d changed a solid's mesh when it was read back (:func:`from_arrays`)."""


def to_arrays(m: manifold3d.Manifold) -> MeshArrays:
    """The solid as arrays that pickle (see :data:`MeshArrays`)."""
    mesh = m.to_mesh64()
    return (np.array(mesh.vert_properties, dtype=np.float64, order="C")[:, :3].copy(),
            np.array(mesh.tri_verts, dtype=np.uint64, order="C"), float(m.volume()), int(m.genus()))


def from_arrays(arrays: MeshArrays) -> manifold3d.Manifold:
    """The solid :func:`to_arrays` gave.

    manifold3d cleans a mesh it is given: it drops degenerate triangles and merges vertices
    closer than its precision (about 1e-15 of the bounding box). Measured on the counter's
    union groups, 15 of 26 lost 2-10 of their 500-4,500 triangles, with volumes changed by
    at most 3e-14 of themselves and the genus kept. That moves the surface by rounding only;
    the plan's exact point test (``Plan.contains``) reads the regions' half-spaces, not
    these meshes. A solid whose volume changed by more than :data:`READ_BACK_VOLUME` of
    itself, or whose genus changed, raises :class:`TidiedMesh`."""
    v, f, vol, genus = arrays
    if len(f) == 0:
        return manifold3d.Manifold()
    m = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=v, tri_verts=f))
    if abs(m.volume() - vol) > READ_BACK_VOLUME * abs(vol) or m.genus() != genus:
        raise TidiedMesh(f"volume {vol!r} genus {genus} read back as {m.volume()!r} genus {m.genus()}")
    return m


def _union_groups(groups: list[list[Any]]) -> MeshArrays:
    """Worker task: the union of each group of solids (evaluated), then of the groups."""
    return to_arrays(_eager(union([_eager(union([_solid(s) for s in g])) for g in groups])))


def _union_meshes(meshes: list[MeshArrays]) -> MeshArrays:
    """Worker task: the union of solids sent as arrays (evaluated)."""
    return to_arrays(_eager(union([from_arrays(a) for a in meshes])))


def _union_on(runner: Executor, solids: Sequence[Any], levels: list[list[np.ndarray]],
              check: Callable[[], None] | None = None) -> manifold3d.Manifold:
    """:func:`union_local`'s groups on ``runner``: the first two levels in one task per
    second-level group, each further level one task per group; the last batch here.
    ``check()`` is called as each task's result comes in (the tasks not started are
    cancelled when it raises)."""
    first, second = levels[0], levels[1]
    futures = [runner.submit(_union_groups, [[solids[i] for i in first[g]] for g in idx])
               for idx in second]
    items = _results(futures, check)
    for level in levels[2:]:
        futures = [runner.submit(_union_meshes, [items[i] for i in idx]) for idx in level]
        items = _results(futures, check)
    return union([from_arrays(a) for a in items])


def _results(futures: list[Any], check: Callable[[], None] | None) -> list[MeshArrays]:
    tick = check if check is not None else _no_check
    out = []
    try:
        for f in futures:
            out.append(f.result())
            tick()
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    return out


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
