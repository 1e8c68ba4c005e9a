"""Closed meshes from boolean results: every edge shared by exactly two triangles (what
2-manifold mesh formats, glTF readers and ``trimesh.Trimesh.is_watertight`` expect).

A boolean result may touch itself along an edge or at a vertex; manifold3d's mesh then has
one vertex where two sheets meet. :func:`split_sheets` gives each sheet its own copies.
A cell cut from a result along a collapsed film keeps a hole there; :func:`close_holes`
fills it.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph


def split_sheets(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closed, consistently oriented surface (``vertices`` (n, 3), ``faces`` (m, 3)
    indices) with its vertices split where sheets of the solid touch, so that every edge is
    shared by exactly two triangles: (vertices (n', 3) with n' >= n, faces (m, 3), the same
    triangles in the same order).

    A solid may touch itself along an edge (two lobes of a viewing region meeting on a
    workspace face): manifold3d's mesh then has four (or 2k) triangles on one edge, which
    no 2-manifold mesh format accepts. The triangles on such an edge are paired, each one
    running along it with one running the other way; corners of a vertex joined across
    paired edges form a fan, and each fan gets its own copy of the vertex. Around the edge,
    the triangles are first paired across the solid's inside (the wedge a triangle's normal
    points away from), which keeps the lobes apart. Where the fans of both ends of the edge
    still hold both pairs (the lobes meet around the ends too, so each end's link is one
    curve through the edge twice), the next pairing in angle splits them (it smooths the
    double point of both links), and the fans are found again. A surface with no such edge
    comes back unchanged (the same arrays)."""
    faces = np.asarray(faces, dtype=np.int64)
    order, starts, counts = edge_groups(faces)
    if (counts == 2).all():
        return vertices, faces
    two = starts[:-1][counts == 2]
    fixed = np.stack([order[two], order[two + 1]], axis=1)
    shared: list[tuple[np.ndarray, np.ndarray]] = []  # (forward, backward) ids in angle order
    shift: list[int] = []
    for e in np.nonzero(counts > 2)[0]:
        fwd, bwd, r = _around_edge(vertices, faces, order[starts[e]:starts[e + 1]])
        if len(fwd) == len(bwd):
            shared.append((fwd, bwd))
            shift.append(r)
    new_vertices, new_faces = vertices, faces
    for _ in range(8):
        more = [(int(f[i]), int(bk[(i + r) % len(bk)])) for (f, bk), r in zip(shared, shift)
                for i in range(len(f))]
        pairs = np.vstack([fixed, np.asarray(more, dtype=np.int64).reshape(-1, 2)])
        new_vertices, new_faces = _split_fans(vertices, faces, pairs)
        crowded = _crowded_edges(new_faces, [f[0] for f, _ in shared])
        if not crowded:
            break
        for i in crowded:
            shift[i] = (shift[i] + 1) % len(shared[i][1])
    return new_vertices, new_faces


def _around_edge(vertices: np.ndarray, faces: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The directed edges ``ids`` (3 t + k, more than two) on one mesh edge: those running
    one way and those running the other, each sorted by the angle of their triangle's third
    vertex about the edge, and the shift ``r`` that pairs forward ``i`` with backward
    ``i + r`` across the solid's inside (0 when rounding leaves that unclear)."""
    t, k = ids // 3, ids % 3
    u = faces[t, k]
    p = np.asarray(vertices[u[0]], dtype=np.float64)
    q = np.asarray(vertices[faces[t[0], (k[0] + 1) % 3]], dtype=np.float64)
    forward = u == u[0]
    length = float(np.linalg.norm(q - p))
    if not length > 0:  # an edge of zero length: no angles, any pairing of opposite runs
        return ids[forward], ids[~forward], 0
    axis = (q - p) / length
    ref = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    ref /= np.linalg.norm(ref)
    third = np.asarray(vertices, dtype=np.float64)[faces[t, (k + 2) % 3]] - p
    angle = np.arctan2(third @ np.cross(axis, ref), third @ ref)
    s = np.argsort(angle, kind="stable")
    fwd, bwd = ids[s][forward[s]], ids[s][~forward[s]]
    n = len(s)
    if len(fwd) != len(bwd) or not all(forward[s[i]] != forward[s[(i + 1) % n]] for i in range(n)):
        return fwd, bwd, 0
    tri = np.asarray(vertices, dtype=np.float64)[faces[t]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # its inside is the wedge ahead of it (in increasing angle)
    ahead = np.einsum("ij,ij->i", normal, np.cross(axis, third)) < 0
    # alternating in angle: forward i sits between backward i - 1 and i when a forward one
    # comes first, between backward i and i + 1 otherwise
    k_ = len(bwd)
    if forward[s[0]]:
        return fwd, bwd, 0 if ahead[s[0]] else k_ - 1
    return fwd, bwd, 1 % k_ if ahead[s[1]] else 0


def _split_fans(vertices: np.ndarray, faces: np.ndarray, pairs: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """One vertex per fan: corners (3 t + k) of a vertex joined across the paired directed
    edges ``pairs`` (q, 2) (i runs u -> v, j runs v -> u)."""
    m = len(faces)
    ti, ki, tj, kj = pairs[:, 0] // 3, pairs[:, 0] % 3, pairs[:, 1] // 3, pairs[:, 1] % 3
    # corner ki of ti (u) meets corner kj + 1 of tj; corner ki + 1 of ti (v) meets kj of tj
    rows = np.concatenate([3 * ti + ki, 3 * ti + (ki + 1) % 3])
    cols = np.concatenate([3 * tj + (kj + 1) % 3, 3 * tj + kj])
    graph = scipy.sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * m, 3 * m))
    _, group = scipy.sparse.csgraph.connected_components(graph, directed=False)
    first = np.full(group.max() + 1, -1, dtype=np.int64)
    first[group[::-1]] = np.arange(3 * m)[::-1]  # the first corner of each fan
    return np.asarray(vertices)[faces.ravel()[first]], group.reshape(m, 3).astype(np.int64)


def edge_groups(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The directed edges of ``faces`` (m, 3) grouped by the edge they lie on: ``order``
    (3 m,) directed-edge ids (3 t + k: triangle t's edge k runs ``faces[t, k]`` ->
    ``faces[t, (k + 1) % 3]``) sorted by edge, ``starts`` (e + 1,) where each edge's ids
    begin in ``order`` (and the end), ``counts`` (e,) the triangles on each edge."""
    faces = np.asarray(faces, dtype=np.int64)
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    key = np.minimum(a, b) * (int(faces.max(initial=0)) + 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    starts = np.concatenate([[0], np.flatnonzero(sk[1:] != sk[:-1]) + 1, [len(sk)]])
    return order, starts, np.diff(starts)


def _crowded_edges(faces: np.ndarray, probes: list[int]) -> list[int]:
    """Which of the directed edges ``probes`` (3 t + k) still lie on an edge of more than
    two triangles of ``faces``: their positions in ``probes``."""
    order, starts, counts = edge_groups(faces)
    edge_of = np.empty(len(order), dtype=np.int64)
    edge_of[order] = np.repeat(np.arange(len(counts)), counts)
    return [i for i, d in enumerate(probes) if counts[edge_of[d]] > 2]


def close_holes(faces: np.ndarray) -> np.ndarray:
    """``faces`` (m, 3) with the holes of the surface filled: triangles (m', 3), m' >= m, the
    given ones first. A hole is a loop of edges that one triangle each runs along (in the
    loop's direction) and none the other way; it is filled by a fan of triangles running
    the other way, from the loop's first vertex, so the surface stays consistently oriented.
    Meant for films: a cell of a boolean result whose triangles on a collapsed film went to
    the film (:func:`planner.silhouette.split_cells`) keeps a hole of about no area there."""
    faces = np.asarray(faces, dtype=np.int64)
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    n = int(faces.max(initial=0)) + 1
    # directed edges that run more often one way than the other: the surplus is the boundary
    keys, inv = np.unique(np.concatenate([a * n + b, b * n + a]), return_inverse=True)
    surplus = np.bincount(inv.ravel(), weights=np.repeat([1.0, -1.0], len(a))).round().astype(np.int64)
    out: dict[int, list[int]] = {}
    for k, c in zip(keys[surplus > 0].tolist(), surplus[surplus > 0].tolist()):
        out.setdefault(k // n, []).extend([k % n] * c)
    added: list[list[int]] = []
    while out:
        start = next(iter(out))
        loop = [start]
        while True:
            nxt = out[loop[-1]].pop()
            if not out[loop[-1]]:
                del out[loop[-1]]
            if nxt == start:
                break
            loop.append(nxt)
            if loop[-1] not in out:  # an open chain (not a hole's loop): leave it
                loop = []
                break
        added.extend([loop[0], loop[i + 1], loop[i]] for i in range(1, len(loop) - 1))
    if not added:
        return faces
    return np.vstack([faces, np.asarray(added, dtype=np.int64)])
