"""Parts: a cleaned float64 triangle mesh and its planar faces.

A *face* is a maximal set of edge-connected, coplanar triangles: the polygon a CAD face
was tessellated into. Each face has loops (its outer boundary and its holes) as ordered
3-D vertex cycles, and an id that is stable for the same file (faces are numbered by their
lowest triangle index).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cached_property
from typing import BinaryIO

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from planner.errors import PartError
from planner.io.mesh import read_mesh
from planner.polygon import merge_convex, partition_2d, plane_frame, signed_area_2d
from planner.winding import winding_number

#: default limit on the number of triangles of a part (configurable per call)
DEFAULT_MAX_TRIANGLES = 500_000

#: triangles whose normals differ by less than this angle (radians) may share a face
COPLANAR_ANGLE = 1e-5


@dataclass(frozen=True)
class Face:
    """A planar face of a part.

    Attributes
    ----------
    id : int
        Stable index of the face in ``part.faces``.
    normal : (3,) float64
        Outward unit normal.
    area : float
        Area in square part units.
    centroid : (3,) float64
        Area centroid, part units.
    loops : list of (k, 3) float64
        ``loops[0]`` is the outer boundary, counter-clockwise seen from the front; the
        rest are holes, clockwise seen from the front.
    triangles : (m,) int64
        Indices into ``part.mesh.faces``.
    """

    id: int
    normal: np.ndarray
    area: float
    centroid: np.ndarray
    loops: list[np.ndarray]
    triangles: np.ndarray

    @property
    def offset(self) -> float:
        """Plane offset ``d`` with ``normal · x = d`` on the face."""
        return float(self.normal @ self.centroid)


@dataclass
class Part:
    """A part mesh ready for planning.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        float64 vertices, duplicate vertices merged, degenerate triangles removed.
    units : str or None
        Units of the coordinates, from the file or the caller.
    sha256 : str
        Digest of the source bytes.
    name : str
        A label (the file name when loaded from a path).
    """

    mesh: trimesh.Trimesh
    units: str | None = None
    sha256: str = ""
    name: str = "part"
    _faces: list[Face] | None = field(default=None, repr=False)

    @property
    def watertight(self) -> bool:
        """True when every edge is shared by exactly two consistently wound triangles."""
        return bool(self.mesh.is_watertight and self.mesh.is_winding_consistent)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds, part units."""
        return np.asarray(self.mesh.bounds, dtype=np.float64)

    @property
    def scale(self) -> float:
        """Length of the bounding box diagonal, part units."""
        return float(np.linalg.norm(np.ptp(self.bounds, axis=0)))

    @property
    def faces(self) -> list[Face]:
        """The planar faces, computed once."""
        if self._faces is None:
            self._faces = extract_faces(self.mesh)
        return self._faces

    def moved(self, offset: np.ndarray) -> Part:
        """The same part with every point moved by ``offset`` (3,) part units: the mesh's
        vertices, and the faces' centroids and loops (carried over, not extracted again, so
        ids, normals and triangles stay as they are)."""
        d = np.asarray(offset, dtype=np.float64).reshape(3)
        mesh = trimesh.Trimesh(np.asarray(self.mesh.vertices) + d, np.asarray(self.mesh.faces), process=False)
        faces = [Face(f.id, f.normal, f.area, f.centroid + d, [loop + d for loop in f.loops], f.triangles)
                 for f in self.faces]
        return Part(mesh=mesh, units=self.units, sha256=self.sha256, name=self.name, _faces=faces)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(n_faces, 3) float64: the faces' outward unit normals, in id order."""
        return np.array([f.normal for f in self.faces], dtype=np.float64).reshape(-1, 3)

    @cached_property
    def face_offsets(self) -> np.ndarray:
        """(n_faces,) float64: the faces' plane offsets ``normal · centroid`` (part units),
        in id order; a plan reads them for every face (the counter has 77,000)."""
        centroids = np.array([f.centroid for f in self.faces], dtype=np.float64).reshape(-1, 3)
        return (self.face_normals * centroids).sum(axis=1)

    @cached_property
    def triangle_face(self) -> np.ndarray:
        """(n_triangles,) int64: the face id of each mesh triangle."""
        out = np.empty(len(self.mesh.faces), dtype=np.int64)
        for f in self.faces:
            out[f.triangles] = f.id
        return out


#: elements (target vertices x faces) of one block of :func:`face_sides` (bounds its arrays
#: for a target of many vertices: a whole face with holes can have thousands)
SIDES_BLOCK = 1 << 22


def face_heights(part: Part, normal: np.ndarray, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """The least and the greatest height (n_faces,) of each face's vertices above the plane
    ``normal · x = offset`` (part units), faces in id order."""
    tf = part.triangle_face
    heights = np.asarray(part.mesh.vertices) @ normal - offset
    tri_h = heights[np.asarray(part.mesh.faces)]
    lo = np.full(len(part.faces), np.inf)
    hi = np.full(len(part.faces), -np.inf)
    np.minimum.at(lo, tf, tri_h.min(axis=1))
    np.maximum.at(hi, tf, tri_h.max(axis=1))
    return lo, hi


def face_sides(part: Part, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least and the greatest signed distance (n_faces,) of the ``points`` (k, 3) from
    each face's plane (positive on its outer side; part units), faces in id order."""
    normals, offsets = part.face_normals, part.face_offsets
    s_min = np.empty(len(offsets))
    s_max = np.empty(len(offsets))
    step = max(1, SIDES_BLOCK // max(1, len(points)))
    for k in range(0, len(offsets), step):
        s = points @ normals[k:k + step].T - offsets[k:k + step]  # (k, block)
        s_min[k:k + step] = s.min(axis=0)
        s_max[k:k + step] = s.max(axis=0)
    return s_min, s_max


def load_part(
    source: str | os.PathLike[str] | bytes | BinaryIO | trimesh.Trimesh | trimesh.Scene,
    *,
    file_type: str | None = None,
    units: str | None = None,
    max_triangles: int = DEFAULT_MAX_TRIANGLES,
    name: str | None = None,
) -> Part:
    """Load and check a part mesh.

    Parameters
    ----------
    source
        A path, the file's bytes (give ``file_type``), a binary file object, or a trimesh.
    file_type
        ``stl``, ``obj``, ``ply``, ``off``, ``glb``, ``gltf``, ``3mf`` or ``step``;
        taken from the path's extension when not given.
    units
        Units of the coordinates, overriding what the file declares.
    max_triangles
        Refuse larger meshes (``PartError`` of kind ``too_large``).

    Raises
    ------
    PartError
        Empty, unreadable or unsupported file, NaN/inf coordinates, no faces, too large.
    """
    mesh, file_units, digest = read_mesh(source, file_type=file_type)
    if len(mesh.vertices) == 0 and len(mesh.faces) == 0:
        raise PartError("the mesh has no vertices and no faces", kind="no_faces")
    if not np.all(np.isfinite(mesh.vertices)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(mesh.vertices), axis=1)))
        raise PartError(
            f"the mesh has {bad} vertices with NaN or infinite coordinates", kind="non_finite"
        )
    if len(mesh.faces) == 0:
        raise PartError(
            f"the mesh has {len(mesh.vertices)} vertices but no triangles (a point cloud?)",
            kind="no_faces",
        )
    if len(mesh.faces) > max_triangles:
        raise PartError(
            f"the mesh has {len(mesh.faces)} triangles, more than the limit of {max_triangles}; "
            "simplify it or raise the limit",
            kind="too_large",
        )
    if mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices):
        raise PartError("the mesh has triangles that index missing vertices", kind="unreadable")
    mesh = clean_mesh(mesh)
    if len(mesh.faces) == 0:
        raise PartError("every triangle of the mesh has zero area", kind="no_faces")
    label = name or (os.path.basename(os.fspath(source)) if isinstance(source, (str, os.PathLike)) else "part")
    return Part(mesh=mesh, units=units or file_units, sha256=digest, name=label)


def clean_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge duplicate vertices (within 1e-9 × size), drop zero-area and repeated triangles,
    and wind a closed mesh outward (:func:`_outward`)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    size = float(np.linalg.norm(np.ptp(v, axis=0))) or 1.0
    q = np.round(v / (size * 1e-9)).astype(np.int64)
    _, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
    v = v[first]
    f = inverse.reshape(-1)[f]
    tri = v[f]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]) & (area2 > (size**2) * 1e-18)
    f = f[ok]
    # repeated triangles (same vertex set) contribute nothing new as occluders
    _, uniq = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    f = f[np.sort(uniq)]
    out = trimesh.Trimesh(vertices=v, faces=f, process=False)
    out.remove_unreferenced_vertices()
    return _outward(out)


#: most bodies whose nesting :func:`_outward` works out; a mesh of more is turned whole when
#: its volume is negative (the containment test costs bodies x bodies boxes)
MAX_BODIES = 2000
#: vertices of a body tested against another body's winding number
NEST_PROBES = 8


def _outward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The closed mesh with its bodies wound outward. The face sets read the normals: with
    them pointing into the material the front-facing faces were the back faces, and the
    solid was not removed (``angle_block.STL`` inside out counted 48 of 1,275 points inside
    its material as viewpoints); some exporters write mirrored parts inside out.

    A body lies *inside* another when most of :data:`NEST_PROBES` of its vertices have a
    winding number above 1/2 in magnitude against the other's triangles (tested only where
    its bounding box lies in the other's). A *free* body (inside no other) with a negative
    volume is turned, and so is every body inside one turned: a cavity (wound inward on
    purpose) keeps its winding relative to the body around it. A body inside another that
    was not turned is left as it is (a cavity and a solid overlapping its container differ
    only by their winding). The triangles of a body wound some one way, some the other, are
    first wound as their body's first triangle; if a body then lies inside another, whose
    winding then says nothing, the mesh is left as it was (planned as open sheets, with a
    warning). A mesh of more than :data:`MAX_BODIES` bodies is turned whole when its volume
    is negative. Open meshes are left as they are."""
    if not mesh.is_watertight:
        return mesh
    fixed = mesh
    if not mesh.is_winding_consistent:
        fixed = mesh.copy()
        trimesh.repair.fix_winding(fixed)
        if not fixed.is_winding_consistent:
            return mesh
    f = np.asarray(fixed.faces)
    v = np.asarray(fixed.vertices)
    body = trimesh.graph.connected_component_labels(fixed.face_adjacency, node_count=len(f))
    n = int(body.max()) + 1
    tri = v[f]
    volume = np.bincount(body, weights=np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0,
                         minlength=n)
    if fixed is mesh and (volume >= 0).all():
        return mesh
    if n > MAX_BODIES:
        if fixed is not mesh and n > 1:
            return mesh
        return _turn(fixed, np.ones(len(f), dtype=bool)) if volume.sum() < 0 else fixed
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    np.minimum.at(lo, body, tri.min(axis=1))
    np.maximum.at(hi, body, tri.max(axis=1))
    eps = 1e-9 * float(np.linalg.norm(np.ptp(v, axis=0)))
    order = np.argsort(body, kind="stable")
    first = np.searchsorted(body[order], np.arange(n))
    count = np.bincount(body, minlength=n)

    def inside(b: int, c: int) -> bool:
        """Whether body ``b`` lies inside body ``c`` (whose box holds ``b``'s)."""
        verts = np.unique(f[order[first[b]:first[b] + count[b]]].ravel())
        probes = verts[np.linspace(0, len(verts) - 1, min(NEST_PROBES, len(verts))).round().astype(np.int64)]
        own = trimesh.Trimesh(v, f[order[first[c]:first[c] + count[c]]], process=False)
        return bool((np.abs(winding_number(own, v[probes])) > 0.5).mean() > 0.5)

    # boxes first (n x n), the winding numbers only where one box holds another
    boxed = (lo[:, None] >= lo[None] - eps).all(axis=2) & (hi[:, None] <= hi[None] + eps).all(axis=2)
    np.fill_diagonal(boxed, False)
    holders: list[list[int]] = [[] for _ in range(n)]
    for b, c in np.argwhere(boxed):
        if inside(int(b), int(c)):
            holders[int(b)].append(int(c))
    if fixed is not mesh and any(holders):
        return mesh
    turned = np.array([not holders[b] and volume[b] < 0 for b in range(n)])
    turned |= np.array([any(turned[c] for c in holders[b]) for b in range(n)], dtype=bool)
    if not turned.any():
        return fixed
    return _turn(fixed, turned[body])


def _turn(mesh: trimesh.Trimesh, which: np.ndarray) -> trimesh.Trimesh:
    """The mesh with the triangles ``which`` ((m,) bool) wound the other way."""
    f = np.array(mesh.faces)
    f[which] = f[which][:, ::-1]
    return trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.ascontiguousarray(f), process=False)


def extract_faces(mesh: trimesh.Trimesh) -> list[Face]:
    """Group coplanar, edge-connected triangles into planar faces with loops."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    n_tri = len(f)
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    normals = cross / np.maximum(area2, 1e-300)[:, None]
    size = float(np.linalg.norm(np.ptp(v, axis=0))) or 1.0

    # connected components of the graph of triangle pairs that share an edge and one plane
    pairs = np.zeros((0, 2), dtype=np.int64)
    if n_tri > 1 and len(mesh.face_adjacency):
        adj = mesh.face_adjacency
        a, b = adj[:, 0], adj[:, 1]
        same_dir = np.einsum("ij,ij->i", normals[a], normals[b]) > np.cos(COPLANAR_ANGLE)
        far = v[mesh.face_adjacency_unshared[:, 1]]  # b's vertex off the shared edge
        dist = np.abs(np.einsum("ij,ij->i", far - tri[a, 0], normals[a]))
        pairs = adj[same_dir & (dist <= size * 1e-9)]
    graph = coo_matrix(
        (np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n_tri, n_tri)
    )
    _, roots = connected_components(graph, directed=False)
    order = np.argsort(roots, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(roots[order])) + 1)
    groups.sort(key=lambda g: int(g.min()))

    faces: list[Face] = []
    multi = [k for k, g in enumerate(groups) if len(g) > 1]
    boundary = dict(zip(multi, _boundary_edges(f, [groups[k] for k in multi])))
    centres = tri.mean(axis=1)
    for fid, g in enumerate(groups):
        if len(g) == 1:  # a lone triangle (curved surfaces): no loop search needed
            t = int(g[0])
            faces.append(Face(id=fid, normal=normals[t], area=0.5 * float(area2[t]),
                              centroid=centres[t], loops=[tri[t].copy()], triangles=g))
            continue
        g = np.sort(g)
        w = area2[g]
        area = 0.5 * float(w.sum())
        nrm = (cross[g]).sum(axis=0)
        nrm /= np.linalg.norm(nrm)
        cen = (tri[g].mean(axis=1) * w[:, None]).sum(axis=0) / w.sum()
        loops = _face_loops(v, boundary[fid], nrm, cen)
        faces.append(Face(id=fid, normal=nrm, area=area, centroid=cen, loops=loops, triangles=g))
    return faces


def _boundary_edges(f: np.ndarray, groups: list[np.ndarray]) -> list[np.ndarray]:
    """For each group of triangles (indices into ``f`` (n, 3), disjoint), its boundary edges (b, 2):
    the directed edges no other triangle of the group shares, each triangle's first edges
    (vertices 0-1) first, then its second, then its third, triangles in index order. All
    groups at once: one sort of the mesh's edges rather than one per face (the counter's
    77,000 faces took 2.2 s one by one)."""
    if not groups:
        return []
    mine = np.concatenate(groups)
    gid = np.repeat(np.arange(len(groups)), [len(g) for g in groups])
    f = f[mine]
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    tri_of = np.tile(mine, 3)
    nth = np.repeat(np.arange(3), len(f))
    g_of = np.tile(gid, 3)
    lo, hi = edges.min(axis=1), edges.max(axis=1)
    order = np.lexsort((hi, lo, g_of))
    key = np.stack([g_of[order], lo[order], hi[order]], axis=1)
    start = np.ones(len(order), dtype=bool)
    start[1:] = (key[1:] != key[:-1]).any(axis=1)
    run = np.cumsum(start) - 1
    counts = np.bincount(run)
    single = np.zeros(len(order), dtype=bool)
    single[order] = counts[run] == 1
    keep = np.flatnonzero(single)
    # within a group: by which edge of its triangle, then by triangle
    keep = keep[np.lexsort((tri_of[keep], nth[keep], g_of[keep]))]
    cut = np.searchsorted(g_of[keep], np.arange(len(groups) + 1))
    return [edges[keep[cut[k]:cut[k + 1]]] for k in range(len(groups))]


def _face_loops(v: np.ndarray, boundary: np.ndarray, normal: np.ndarray, centroid: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of a face from its boundary edges (b, 2) (:func:`_boundary_edges`):
    outer first (CCW from the front), then holes."""
    frame = plane_frame(normal, centroid)
    nxt: dict[int, list[int]] = {}
    for a, b in boundary.tolist():
        nxt.setdefault(a, []).append(b)
    used: set[tuple[int, int]] = set()
    loops: list[list[int]] = []
    for a0, b0 in boundary.tolist():
        if (a0, b0) in used:
            continue
        loop = [a0]
        used.add((a0, b0))
        cur = b0
        prev = a0
        guard = 0
        while cur != a0 and guard <= len(boundary):
            guard += 1
            loop.append(cur)
            cands = [c for c in nxt.get(cur, []) if (cur, c) not in used]
            if not cands:
                break
            if len(cands) > 1:  # a pinch vertex: take the sharpest right turn to keep loops simple
                p2 = frame.to_2d(v[[prev, cur] + cands])
                din = p2[1] - p2[0]
                angs = []
                for k in range(len(cands)):
                    dout = p2[2 + k] - p2[1]
                    angs.append(np.arctan2(din[0] * dout[1] - din[1] * dout[0], din @ dout))
                c = cands[int(np.argmin(angs))]
            else:
                c = cands[0]
            used.add((cur, c))
            prev, cur = cur, c
        if len(loop) >= 3:
            loops.append(loop)
    pts = [v[lp] for lp in loops]
    if len(pts) == 1:
        return pts
    areas = [signed_area_2d(frame.to_2d(p)) for p in pts]
    order = sorted(range(len(pts)), key=lambda k: -areas[k])
    return [pts[k] for k in order]


def face_convex_pieces(part: Part, face: Face) -> list[np.ndarray]:
    """Convex pieces (each (k, 3), counter-clockwise from the front) of a face: its own
    triangles merged by Hertel–Mehlhorn (valid even when the face's loops pinch), or, when
    that gives more pieces and the loops make a valid polygon, a partition of the loops
    themselves (``planner.polygon.partition_2d``; a CAD tessellation's slivers merge badly:
    ``fandisk.obj``'s largest recessed face, 27 pieces from its triangles, 12 from its
    loop)."""
    v = np.asarray(part.mesh.vertices)
    tri = np.asarray(part.mesh.faces)[face.triangles]
    if len(tri) == 1:
        return [v[tri[0]]]
    frame = plane_frame(face.normal, face.centroid)
    used, local = np.unique(tri, return_inverse=True)
    pts2d = frame.to_2d(v[used])
    local = local.reshape(-1, 3)
    p = pts2d[local]
    ccw = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
           - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])) > 0
    local[~ccw] = local[~ccw][:, ::-1]
    own = [v[used[cyc]] for cyc in merge_convex(pts2d, local)]
    if len(own) <= 2 or not face.loops:
        return own
    # the loops in 2-D, the outer counter-clockwise and the holes clockwise, with their 3-D points
    rings3d = []
    for k, loop in enumerate(face.loops):
        loop = np.asarray(loop, dtype=np.float64)
        if (signed_area_2d(frame.to_2d(loop)) > 0) != (k == 0):
            loop = loop[::-1]
        rings3d.append(loop)
    rings2d = [frame.to_2d(r) for r in rings3d]
    try:
        _, cycles = partition_2d(rings2d[0], rings2d[1:])
    except ValueError:  # a ring shapely cannot read (fewer than 3 distinct points)
        return own
    if not cycles or len(cycles) >= len(own):
        return own
    # the pieces must cover the face: their area is the face's (a polygon shapely mends
    # differently, or triangles lost to rounding, would not)
    area = sum(abs(signed_area_2d(frame.to_2d(c))) for c in own)
    pts3d = np.vstack(rings3d)
    pieces = [pts3d[cyc] for cyc in cycles]
    if abs(sum(abs(signed_area_2d(frame.to_2d(c))) for c in pieces) - area) > 1e-9 * area:
        return own
    return pieces
