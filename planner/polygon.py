"""Planar polygons in 3-D: plane frames, validation, triangulation and convex decomposition.

A polygon is an ``(n, 3)`` float64 array of vertices in order, counter-clockwise when seen
from the side its normal points to (its *front*). Holes are given clockwise or
counter-clockwise; they are re-oriented as needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mapbox_earcut
import numpy as np
import shapely
from shapely.geometry import Polygon as ShapelyPolygon

from planner.errors import TargetError


@dataclass(frozen=True)
class PlaneFrame:
    """An orthonormal frame of a plane: ``origin`` (3,), axes ``u``, ``v`` and ``normal`` (3,).

    ``to_2d`` maps 3-D points of the plane to (n, 2) coordinates along ``u`` and ``v``;
    ``to_3d`` maps them back. ``(u, v, normal)`` is right-handed, so a loop that is
    counter-clockwise seen from the front has positive signed area in 2-D.
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray

    def to_2d(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) points -> (n, 2) plane coordinates."""
        d = np.asarray(points, dtype=np.float64) - self.origin
        return np.column_stack([d @ self.u, d @ self.v])

    def to_3d(self, points2d: np.ndarray) -> np.ndarray:
        """(n, 2) plane coordinates -> (n, 3) points on the plane."""
        p = np.asarray(points2d, dtype=np.float64)
        return self.origin + p[:, :1] * self.u + p[:, 1:2] * self.v

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (n,) of points from the plane, positive in front."""
        return (np.asarray(points, dtype=np.float64) - self.origin) @ self.normal


def newell_normal(loop: np.ndarray) -> np.ndarray:
    """Area vector (3,) of a closed loop (n, 3) by Newell's method: normal times area × 2."""
    p = np.asarray(loop, dtype=np.float64)
    q = np.roll(p, -1, axis=0)
    return np.array([
        float(np.dot(p[:, 1], q[:, 2]) - np.dot(p[:, 2], q[:, 1])),
        float(np.dot(p[:, 2], q[:, 0]) - np.dot(p[:, 0], q[:, 2])),
        float(np.dot(p[:, 0], q[:, 1]) - np.dot(p[:, 1], q[:, 0])),
    ])


def plane_frame(normal: np.ndarray, origin: np.ndarray) -> PlaneFrame:
    """A deterministic right-handed frame of the plane through ``origin`` with ``normal``."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / math.sqrt(float(n @ n))
    # u = helper x n for the world axis least aligned with n (a well-conditioned u), written
    # out: this runs once per face and np.cross costs more than the rest together
    x, y, z = float(n[0]), float(n[1]), float(n[2])
    k = int(np.argmin(np.abs(n)))
    u = np.array([(0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)][k])
    u /= math.sqrt(float(u @ u))
    v = np.array([y * u[2] - z * u[1], z * u[0] - x * u[2], x * u[1] - y * u[0]])
    return PlaneFrame(np.asarray(origin, dtype=np.float64), u, v, n)


def signed_area_2d(loop2d: np.ndarray) -> float:
    """Signed area of a 2-D loop (n, 2): positive when counter-clockwise."""
    x, y = loop2d[:, 0], loop2d[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def dedupe_loop(loop: np.ndarray, tol: float) -> np.ndarray:
    """Drop consecutive duplicate vertices (closer than ``tol``) and a repeated closing vertex."""
    p = np.asarray(loop, dtype=np.float64)
    if len(p) == 0:
        return p
    keep = [0]
    for i in range(1, len(p)):
        if np.linalg.norm(p[i] - p[keep[-1]]) > tol:
            keep.append(i)
    out = p[keep]
    if len(out) > 1 and np.linalg.norm(out[0] - out[-1]) <= tol:
        out = out[:-1]
    return out


def is_convex_2d(loop2d: np.ndarray, tol: float = 1e-12) -> bool:
    """True when the counter-clockwise 2-D loop (n, 2) has no reflex vertex."""
    a = loop2d
    b = np.roll(a, -1, axis=0)
    c = np.roll(a, -2, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - b[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - b[:, 0])
    scale = max(float(np.ptp(a, axis=0).max()), 1e-300) ** 2
    return bool(np.all(cross >= -tol * scale))


def triangulate_2d(outer: np.ndarray, holes: list[np.ndarray]) -> np.ndarray:
    """Triangulate a 2-D polygon with holes; returns (m, 3) indices into the stacked vertices
    ``vstack([outer] + holes)``, each triangle counter-clockwise."""
    rings = [outer] + list(holes)
    verts = np.vstack(rings).astype(np.float64)
    ends = np.cumsum([len(r) for r in rings]).astype(np.uint32)
    tri = np.asarray(mapbox_earcut.triangulate_float64(verts, ends), dtype=np.int64).reshape(-1, 3)
    return _ccw_triangles(verts, tri)


def _ccw_triangles(verts: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """The triangles (m, 3) of indices into ``verts`` (n, 2), each turned counter-clockwise,
    less those of zero area."""
    if len(tri) == 0:
        return tri
    p = verts[tri]
    area = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (
        p[:, 2, 0] - p[:, 0, 0]
    )
    flip = area < 0
    tri[flip] = tri[flip][:, ::-1]
    return tri[np.abs(area) > 0]


def merge_convex(verts2d: np.ndarray, triangles: np.ndarray) -> list[list[int]]:
    """Hertel–Mehlhorn: merge counter-clockwise triangles (m, 3) that share edges into convex
    polygons, removing each shared diagonal whose removal keeps both ends convex.

    Returns a list of vertex-index cycles (counter-clockwise) into ``verts2d`` (n, 2).
    At most four times the optimal number of convex pieces.
    """
    polys: dict[int, list[int]] = {i: [int(a), int(b), int(c)] for i, (a, b, c) in enumerate(triangles)}
    edge_owner: dict[tuple[int, int], int] = {}
    for pid, cyc in polys.items():
        for k in range(3):
            edge_owner[(cyc[k], cyc[(k + 1) % 3])] = pid
    scale = max(float(np.ptp(verts2d, axis=0).max()), 1e-300)
    tol = 1e-12 * scale * scale
    xy = np.asarray(verts2d, dtype=np.float64).tolist()  # Python floats: the same arithmetic, faster per vertex

    def convex_at(prev: int, cur: int, nxt: int) -> bool:
        a, b, c = xy[prev], xy[cur], xy[nxt]
        return (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]) >= -tol

    # longest diagonals first tends to give fewer pieces (a stable order: ties as found)
    found = [(a, b) for (a, b) in edge_owner if (b, a) in edge_owner and a < b]
    ends = np.array(found, dtype=np.int64).reshape(-1, 2)
    length2 = ((verts2d[ends[:, 0]] - verts2d[ends[:, 1]]) ** 2).sum(axis=1)
    diagonals = [found[k] for k in np.argsort(-length2, kind="stable")]
    for a, b in diagonals:
        p1 = edge_owner.get((a, b))
        p2 = edge_owner.get((b, a))
        if p1 is None or p2 is None or p1 == p2:
            continue
        c1, c2 = polys[p1], polys[p2]
        i = c1.index(a)  # c1 has a -> b
        j = c2.index(b)  # c2 has b -> a
        # merged cycle: c1 from b around to a, then c2 from a around to b (exclusive)
        r1 = c1[i + 1 :] + c1[: i + 1]  # starts at b, ends at a
        r2 = c2[j + 1 :] + c2[: j + 1]  # starts at a, ends at b
        merged = r1 + r2[1:-1]
        n = len(merged)
        ia = len(r1) - 1  # a sits at the end of r1, b at the start of merged
        ok = convex_at(merged[ia - 1], merged[ia], merged[(ia + 1) % n]) and convex_at(
            merged[-1], merged[0], merged[1]
        )
        if not ok:
            continue
        del polys[p2]
        polys[p1] = merged
        del edge_owner[(a, b)]
        del edge_owner[(b, a)]
        for k in range(n):
            edge_owner[(merged[k], merged[(k + 1) % n])] = p1
    return list(polys.values())


def delaunay_2d(outer: np.ndarray, holes: list[np.ndarray]) -> np.ndarray | None:
    """The constrained Delaunay triangulation of a valid 2-D polygon with holes (GEOS, through
    shapely), as :func:`triangulate_2d` gives its triangles: (m, 3) counter-clockwise indices
    into ``vstack([outer] + holes)``. None when shapely does not take the polygon as valid
    or a triangle has a corner that is not one of its vertices."""
    rings = [outer] + list(holes)
    verts = np.vstack(rings).astype(np.float64)
    poly = ShapelyPolygon(outer, holes)
    if not poly.is_valid:
        return None
    index = {(float(x), float(y)): i for i, (x, y) in enumerate(verts)}
    tris = []
    for t in getattr(shapely.constrained_delaunay_triangles(poly), "geoms", []):
        corners = [index.get((float(x), float(y))) for x, y in np.asarray(t.exterior.coords)[:3]]
        if any(c is None for c in corners):
            return None
        tris.append(corners)
    if not tris:
        return None
    return _ccw_triangles(verts, np.asarray(tris, dtype=np.int64))


def partition_2d(outer: np.ndarray, holes: list[np.ndarray]) -> tuple[np.ndarray, list[list[int]]]:
    """Convex pieces of a 2-D polygon with holes (``outer`` counter-clockwise, ``holes``
    clockwise): the stacked vertices (n, 2) and each piece's counter-clockwise index cycle
    into them. Of the Hertel–Mehlhorn merges of two triangulations, ear clipping
    (:func:`triangulate_2d`) and constrained Delaunay (:func:`delaunay_2d`), the one with
    fewer pieces: every target piece and every occluding piece multiplies the regions of a
    plan, and ear clipping's slivers merge badly (``fandisk.obj``'s largest recessed face, 37
    vertices: 20 pieces, 12 from the Delaunay triangles)."""
    verts = np.vstack([outer] + list(holes)).astype(np.float64)
    best = merge_convex(verts, triangulate_2d(outer, holes))
    cdt = delaunay_2d(outer, holes)
    if cdt is not None and len(cdt):
        other = merge_convex(verts, cdt)
        if len(other) < len(best):
            best = other
    return verts, best


def pieces_bound_2d(loops2d: Sequence[np.ndarray]) -> int:
    """A lower bound on the convex pieces of a 2-D polygon with holes, ``loops2d[0]`` its
    outer loop and the rest its holes (either orientation): ``ceil(r / 2) + 1 - h`` for ``r``
    reflex vertices and ``h`` holes (Chazelle's bound: each reflex vertex ends a cut, a cut
    resolves at most its two ends, and every cut but those joining a hole adds a piece). A
    turn smaller than 1e-9 x the product of its edges' lengths is a straight vertex."""
    reflex = 0
    for k, loop in enumerate(loops2d):
        p = np.asarray(loop, dtype=np.float64)
        a = p - np.roll(p, 1, axis=0)
        b = np.roll(p, -1, axis=0) - p
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        scale = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        turn = np.sign(signed_area_2d(p)) * cross
        # the outer loop's vertices turning against it, a hole's turning with it
        reflex += int(np.count_nonzero(turn < -1e-9 * scale if k == 0 else turn > 1e-9 * scale))
    return max(1, -(-reflex // 2) + 1 - (len(loops2d) - 1))


def convex_pieces(frame: PlaneFrame, outer2d: np.ndarray, holes2d: list[np.ndarray]) -> list[np.ndarray]:
    """Split a planar polygon with holes into convex pieces (:func:`partition_2d`), each a
    CCW (k, 3) loop in 3-D."""
    outer2d = np.asarray(outer2d, dtype=np.float64)
    if signed_area_2d(outer2d) < 0:
        outer2d = outer2d[::-1]
    holes2d = [h[::-1] if signed_area_2d(h) > 0 else h for h in map(np.asarray, holes2d)]
    if not holes2d and is_convex_2d(outer2d):
        return [frame.to_3d(outer2d)]
    verts, cycles = partition_2d(outer2d, holes2d)
    return [frame.to_3d(verts[cyc]) for cyc in cycles]


def validate_polygon(
    points: np.ndarray | Sequence[Sequence[float]], holes: Sequence[np.ndarray] = (), *,
    rel_tol: float = 1e-6
) -> tuple[PlaneFrame, np.ndarray, list[np.ndarray]]:
    """Check that a 3-D polygon with holes is a usable planar target.

    Returns its plane frame and the outer loop and holes in 2-D plane coordinates.
    Raises :class:`TargetError` when it has fewer than 3 distinct vertices, is not planar
    within ``rel_tol`` × its size, has zero area, self-intersects, or a hole is not inside it.
    """
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TargetError(f"polygon vertices must be numbers: {exc}", kind="bad_shape") from exc
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise TargetError(
            f"polygon must be a list of [x, y, z] vertices, got an array of shape {pts.shape}",
            kind="bad_shape",
        )
    if not np.all(np.isfinite(pts)):
        raise TargetError("polygon vertices must be finite numbers", kind="bad_shape")
    size = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
    tol = max(size, 1e-300) * 1e-9
    pts = dedupe_loop(pts, tol)
    if len(pts) < 3 or len(np.unique(np.round(pts / max(size, 1e-300), 9), axis=0)) < 3:
        raise TargetError(
            f"polygon needs at least 3 distinct vertices, got {len(pts)}", kind="too_few_vertices"
        )
    centred = pts - pts.mean(axis=0)
    _, sing, vt = np.linalg.svd(centred, full_matrices=False)
    if sing[1] <= size * 1e-9:
        raise TargetError("polygon has zero area (its vertices are collinear)", kind="zero_area")
    normal = vt[2]
    if newell_normal(pts) @ normal < 0:  # counter-clockwise seen from the front
        normal = -normal
    frame = plane_frame(normal, pts.mean(axis=0))
    off = np.abs(frame.height(pts)).max()
    if off > rel_tol * size:
        raise TargetError(
            f"polygon is not planar: a vertex lies {off:.3g} from the best plane "
            f"(tolerance {rel_tol * size:.3g}, i.e. {rel_tol:g} × its size)",
            kind="non_planar",
        )
    outer2d = frame.to_2d(pts)
    shp_outer = ShapelyPolygon(outer2d)
    if not shp_outer.is_valid:
        raise TargetError(
            f"polygon is self-intersecting ({shapely.is_valid_reason(shp_outer)})",
            kind="self_intersecting",
        )
    if shp_outer.area <= (size**2) * 1e-12:
        raise TargetError("polygon has zero area", kind="zero_area")
    holes2d: list[np.ndarray] = []
    for k, h in enumerate(holes):
        try:
            hp = np.asarray(h, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TargetError(f"hole {k}: vertices must be numbers: {exc}", kind="bad_hole") from exc
        if hp.ndim != 2 or hp.shape[1] != 3 or not np.all(np.isfinite(hp)):
            raise TargetError(f"hole {k} must be a list of finite [x, y, z] vertices", kind="bad_hole")
        hp = dedupe_loop(hp, tol)
        if len(hp) < 3:
            raise TargetError(f"hole {k} needs at least 3 distinct vertices", kind="bad_hole")
        hoff = np.abs(frame.height(hp)).max()
        if hoff > rel_tol * size:
            raise TargetError(
                f"hole {k} is not in the polygon's plane (off by {hoff:.3g})", kind="non_planar"
            )
        h2 = frame.to_2d(hp)
        shp_h = ShapelyPolygon(h2)
        if not shp_h.is_valid or shp_h.area <= 0:
            raise TargetError(f"hole {k} is self-intersecting or has zero area", kind="bad_hole")
        if not shp_outer.contains(shp_h):
            raise TargetError(f"hole {k} is not strictly inside the polygon", kind="bad_hole")
        holes2d.append(h2)
    if holes2d:
        full = ShapelyPolygon(outer2d, holes2d)
        if not full.is_valid:
            raise TargetError(
                f"holes overlap each other ({shapely.is_valid_reason(full)})", kind="bad_hole"
            )
    return frame, outer2d, holes2d
