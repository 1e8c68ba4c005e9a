"""Right prisms: a part that is planar polygons with holes swept straight along one axis,
one over another (a perforated plate, a laser-cut sheet, a board; with steps, pockets or
counterbores, a 2.5-D part), and its convex pieces as solids.

A closed solid that is a stack of right prisms ``Q_k × [h_k, h_{k+1}]`` (``Q_k`` a planar
polygon with holes, the cross-section between two consecutive heights) is the union of the
prisms ``C_i = P_i × [h_k, h_{k+1}]`` over the convex pieces ``P_i`` of each ``Q_k``. A sight
line meets the solid exactly when it meets some ``C_i``, so

    O(S, T) = ∪_i O(C_i, T),

and each ``O(C_i, T)`` is convex (``planner.convex.solid_occluded_halfspaces``). The solid
lies inside that union (from a point of ``C_i`` every sight line meets ``C_i``), so, as with
the faces turned toward the target, nothing is removed afterwards. On the 121-hole plate
that is 368 regions, one per convex piece of its face, in place of the 576 of its
back-facing faces' loop trees and hole walls, and their union is the cheaper.

:func:`right_prism` recognises such a part from its planar faces: every face is a cap
(normal along the axis) or a wall (normal across it, tilted so little that its ends shift
by no more than the tolerance), and every vertex lies within the tolerance of a cap's
height. Two walls that meet along an edge lie in different vertical planes, so that edge is
vertical, and the cross-section is the same between two consecutive cap heights. Going up,
it loses the caps facing up at a height and gains those facing down:
``Q_k = (Q_{k-1} − up caps at h_k) ∪ down caps at h_k`` (shapely). That holds for the walls
that bound the caps; a closed sheet of walls alone (no volume, no cap) would pass those
tests and be left out, so the walls' area must be the cross-sections' perimeters times
their layers' heights, the mesh's volume their areas times the heights, and nothing may be
left above the last height.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from shapely.geometry import Polygon as ShapelyPolygon
from shapely.geometry.polygon import orient

from planner.part import Face, Part
from planner.polygon import PlaneFrame, convex_pieces, pieces_bound_2d, plane_frame

#: a face whose normal is within this of the axis (|cos| >= 1 - CAP_COS) is a cap candidate,
#: one within it of the plane across the axis a wall candidate (both then checked to ``tol``)
CAP_COS = 1e-6
#: largest faces whose normals are tried as the axis
AXES_TRIED = 3
#: relative mismatch allowed between the mesh's volume and the stack's, its walls' area and
#: the cross-sections' perimeters times their heights, and a cross-section's convex pieces
#: and its area
AREA_RTOL = 1e-9
#: most layers of a stack (past it the part is not taken as one)
MAX_LAYERS = 64


@dataclass(frozen=True)
class Layer:
    """One prism of a stack: the cross-section ``polygons`` (shapely polygons in the stack's
    ``frame`` coordinates, part units) between the heights ``low`` and ``high`` along the
    axis."""

    low: float
    high: float
    polygons: list[Any]


@dataclass(frozen=True)
class Prism:
    """A part recognised as a stack of right prisms (part units).

    ``axis`` (3,) the unit sweep direction; ``frame`` a plane frame across it (2-D
    coordinates of the cross-sections); ``layers`` bottom first; ``caps`` the faces facing up
    (their face ids: :attr:`face_ids`); :attr:`pieces` the convex prisms, made when first
    read."""

    axis: np.ndarray
    frame: PlaneFrame
    layers: list[Layer]
    caps: list[Face]

    @property
    def face_ids(self) -> list[int]:
        """The ids of the faces facing up."""
        return [f.id for f in self.caps]

    @property
    def low(self) -> float:
        """The bottom's height along the axis."""
        return self.layers[0].low

    @property
    def high(self) -> float:
        """The top's height along the axis."""
        return self.layers[-1].high

    def pieces_bound(self) -> int:
        """A lower bound on :attr:`pieces`' count (``planner.polygon.pieces_bound_2d`` of
        every cross-section)."""
        return sum(pieces_bound_2d(_rings(p)) for layer in self.layers for p in layer.polygons)

    @cached_property
    def pieces(self) -> list[np.ndarray] | None:
        """The convex prisms, each (2k, 3): a convex piece of a layer's cross-section (its k
        vertices at the layer's top, counter-clockwise seen from above,
        ``planner.polygon.convex_pieces``) and its copy at the layer's bottom; None when a
        cross-section's pieces do not add up to its area (a partition that lost some of it
        would leave material out)."""
        out: list[np.ndarray] = []
        for layer in self.layers:
            for poly in layer.polygons:
                rings = _rings(poly)
                pieces = convex_pieces(self.frame, rings[0], rings[1:])
                area = sum(ShapelyPolygon(self.frame.to_2d(q)).area for q in pieces)
                if abs(area - poly.area) > AREA_RTOL * poly.area:
                    return None
                for q in pieces:
                    q = q + (layer.high - q @ self.axis)[:, None] * self.axis  # onto the top
                    out.append(np.vstack([q, q - (layer.high - layer.low) * self.axis]))
        return out


def _snapped(points: np.ndarray, tol: float) -> np.ndarray | None:
    """The 2-D points (n, 2) with every cluster of points within ``tol`` of one another moved
    onto its first point, so that the caps' loops at different heights share their
    coordinates exactly (a turned part's projections differ in the last bits, and the
    cross-sections' booleans would leave slivers along every wall); None when a cluster
    spans more than 4 ``tol`` (chained: not one vertical edge)."""
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    n = len(points)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    first = np.full(label.max() + 1, n)
    np.minimum.at(first, label, np.arange(n))
    out = points[first[label]]
    if np.abs(out - points).max(initial=0.0) > 4 * tol:
        return None
    return out


def _areas(geom: Any, tol: float) -> Any:
    """The polygons of a shapely geometry as a valid multipolygon, with only their areas:
    the lines or points a boolean leaves where polygons touch are dropped, and so are the
    spikes a loop runs out along and back (:func:`_despiked`: a boolean's sliver faces
    leave them, a few ulps wide)."""
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    polys: list[Any] = []
    for p in shapely.get_parts(geom):
        if isinstance(p, ShapelyPolygon) and p.area > 0:
            rings = [_despiked(np.asarray(r.coords)[:-1], tol) for r in (p.exterior, *p.interiors)]
            if len(rings[0]) >= 3:
                q = ShapelyPolygon(rings[0], [r for r in rings[1:] if len(r) >= 3])
                polys.extend(x for x in shapely.get_parts(shapely.make_valid(q) if not q.is_valid else q)
                             if isinstance(x, ShapelyPolygon) and x.area > 0)
    return shapely.MultiPolygon(polys)


def _despiked(ring: np.ndarray, tol: float) -> np.ndarray:
    """The loop (k, 2) less its spikes: a vertex whose neighbours lie within ``tol`` of each
    other is the tip of a spike of no area, and it goes with one of them, until none is
    left."""
    if len(ring) < 3 or (np.linalg.norm(np.roll(ring, 1, axis=0) - np.roll(ring, -1, axis=0), axis=1) > tol).all():
        return ring  # (most loops: none)
    pts = list(map(tuple, ring))
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        for i in range(len(pts)):
            a, c = np.asarray(pts[i - 1]), np.asarray(pts[(i + 1) % len(pts)])
            if np.hypot(*(a - c)) <= tol:
                for j in sorted({i, (i + 1) % len(pts)}, reverse=True):
                    del pts[j]
                changed = True
                break
    return np.asarray(pts, dtype=np.float64).reshape(-1, 2)


def _rings(poly: Any) -> list[np.ndarray]:
    """A shapely polygon's loops (k, 2) without the closing vertex: the outer first."""
    return [np.asarray(r.coords)[:-1] for r in (poly.exterior, *poly.interiors)]


def right_prism(part: Part, tol: float) -> Prism | None:
    """The part as a stack of right prisms (module docstring), or None when it is not one
    (an open mesh, a face neither a cap nor a wall, a vertex between the caps' heights, or
    walls and volume that do not agree with the cross-sections). ``tol``: part units. The
    axes tried are the normals of the :data:`AXES_TRIED` largest faces and the direction
    across the two largest faces that are not parallel (a long extrusion's largest faces
    are walls)."""
    if not part.watertight or not part.faces:
        return None
    normals = part.face_normals
    areas = np.array([f.area for f in part.faces])
    order = np.argsort(-areas)
    axes = [normals[k] for k in order[:AXES_TRIED]]
    across = next((np.cross(normals[order[0]], normals[k]) for k in order[1:]
                   if abs(normals[order[0]] @ normals[k]) < 1 - CAP_COS), None)
    if across is not None:
        axes.append(across / np.linalg.norm(across))
    tried: list[np.ndarray] = []
    for axis in axes:
        if any(abs(axis @ t) > 1 - CAP_COS for t in tried):
            continue
        tried.append(axis)
        prism = _as_stack(part, axis / np.linalg.norm(axis), areas, tol)
        if prism is not None:
            return prism
    return None


def _as_stack(part: Part, axis: np.ndarray, areas: np.ndarray, tol: float) -> Prism | None:
    """The part as a stack of right prisms along ``axis`` (3,), or None."""
    cos = part.face_normals @ axis
    cap = np.abs(cos) >= 1 - CAP_COS
    wall = np.abs(cos) <= CAP_COS
    if not (cap | wall).all() or not (cos > 0).any() or not (cos < 0).any():
        return None
    v = np.asarray(part.mesh.vertices, dtype=np.float64)
    h = np.sort(v @ axis)
    height = float(h[-1] - h[0])
    # the heights: the vertices' heights cut where they jump by more than tol, and each
    # cluster no wider than tol
    cut = np.flatnonzero(np.diff(h) > tol) + 1
    clusters = np.split(h, cut)
    if height <= tol or len(clusters) > MAX_LAYERS + 1 or any(c[-1] - c[0] > tol for c in clusters):
        return None
    levels = np.array([float(c.mean()) for c in clusters])
    # a wall's ends may shift across the axis by at most tol
    if (np.abs(cos[wall]) * height > tol).any():
        return None
    frame = plane_frame(axis, v[0])
    flat = _snapped(frame.to_2d(v), tol)
    if flat is None:
        return None
    index = {p.tobytes(): i for i, p in enumerate(v)}
    ups: list[list[Any]] = [[] for _ in levels]
    downs: list[list[Any]] = [[] for _ in levels]
    for i in np.flatnonzero(cap):
        face = part.faces[int(i)]
        k = int(np.argmin(np.abs(levels - face.centroid @ axis)))
        loops = [flat[[index[p.tobytes()] for p in np.asarray(loop, dtype=np.float64)]] for loop in face.loops]
        (ups if cos[i] > 0 else downs)[k].append(_areas(ShapelyPolygon(loops[0], loops[1:]), tol))
    # exactly first; then, if a cap's loop has a vertex on another's edge that the other
    # lacks (rounding leaves it a few ulps off that edge, and the booleans a sliver along
    # it), with the cross-sections snapped to a grid of tol (GEOS's snap-rounding)
    for grid in (0.0, tol):
        layers = _layers(levels, ups, downs, grid, tol)
        if layers is not None and _agrees(part, layers, areas[wall].sum(), tol if grid else 0.0):
            return Prism(axis=axis, frame=frame, layers=[layer for layer in layers if layer.polygons],
                         caps=[part.faces[int(i)] for i in np.flatnonzero(cap & (cos > 0))])
    return None


def _layers(levels: np.ndarray, ups: list[list[Any]], downs: list[list[Any]], grid: float,
            tol: float) -> list[Layer] | None:
    """The cross-sections between consecutive ``levels`` (heights, bottom first), from the
    caps facing up and down at each (shapely polygons), snapped to ``grid`` (0: exact),
    spikes narrower than ``tol`` dropped (:func:`_areas`); None when something is left above
    the last."""
    section: Any = shapely.MultiPolygon()
    layers: list[Layer] = []
    for k, level in enumerate(levels):
        if ups[k]:
            section = section.difference(shapely.union_all(ups[k]), grid_size=grid or None)
        if downs[k]:
            section = shapely.union(section, shapely.union_all(downs[k]), grid_size=grid or None)
        section = _areas(section, tol)
        polys = [orient(p) for p in shapely.get_parts(section) if p.area > 0]
        if k + 1 < len(levels):
            layers.append(Layer(low=float(level), high=float(levels[k + 1]), polygons=polys))
    scale = max((p.area for layer in layers for p in layer.polygons), default=0.0)
    if not layers or scale <= 0 or section.area > AREA_RTOL * scale:
        return None
    return layers


def _agrees(part: Part, layers: list[Layer], wall_area: float, moved: float) -> bool:
    """True when the mesh's volume is the layers' areas times their heights and its walls'
    area ``wall_area`` their perimeters times their heights (a wall that bounds no cap, a
    sheet of no volume standing on its own that no piece would hold, breaks this), each to
    :data:`AREA_RTOL` and to what moving the cross-sections' vertices by ``moved`` (part
    units) can change."""
    volume = sum(p.area * (layer.high - layer.low) for layer in layers for p in layer.polygons)
    sides = sum(p.length * (layer.high - layer.low) for layer in layers for p in layer.polygons)
    corners = sum((len(p.exterior.coords) + sum(len(r.coords) for r in p.interiors)) * (layer.high - layer.low)
                  for layer in layers for p in layer.polygons)
    if abs(float(part.mesh.volume) - volume) > AREA_RTOL * volume + 2 * moved * sides:
        return False
    return abs(wall_area - sides) <= AREA_RTOL * sides + 4 * moved * corners
