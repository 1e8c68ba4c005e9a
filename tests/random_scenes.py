"""Hypothesis strategies for random visibility scenes (no planner code here).

A scene is built in a *target frame* (target in the plane ``z = 0``, front normal ``+z``,
circumradius about 1) and then optionally moved by a random rigid motion, so the planner
also meets targets and occluders in general position.

Occluder kinds (``Scene.kinds`` records what was drawn):
  ``convex``      floating tilted convex polygon
  ``nonconvex``   floating tilted star-shaped polygon
  ``holed``       large polygon with a convex hole over the target (a window)
  ``touching``    polygon standing on the target plane, one edge on ``z = 0``
  ``straddling``  tilted polygon crossing the target plane beside the target
  ``soup``        a few random triangles (not a polygon)
  ``box``         a closed box (fixture) passed as an extra occluder mesh
Targets: convex, non-convex (star-shaped), either optionally with a convex hole, or with 1 to
4 holes, convex or star-shaped (``scenes(holes="several")``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mapbox_earcut
import numpy as np
import trimesh
from hypothesis import strategies as st


@dataclass
class Scene:
    """A random scene, part units.

    Attributes
    ----------
    target : (n, 3) outer loop, counter-clockwise seen from the front.
    target_holes : list of (m, 3) hole loops.
    normal : (3,) unit front normal of the target.
    soup : (t, 3, 3) occluding triangles of the "part" (open polygons, not watertight).
    fixtures : closed trimesh meshes passed as extra occluders.
    lo, hi : (3,) workspace box corners.
    kinds : the occluder kinds drawn (for messages).
    """

    target: np.ndarray
    target_holes: list[np.ndarray]
    normal: np.ndarray
    soup: np.ndarray
    fixtures: list[trimesh.Trimesh] = field(default_factory=list)
    lo: np.ndarray = None  # type: ignore[assignment]
    hi: np.ndarray = None  # type: ignore[assignment]
    kinds: list[str] = field(default_factory=list)

    def all_triangles(self) -> np.ndarray:
        """(t, 3, 3) every occluding triangle: the soup and the fixtures."""
        parts = [self.soup.reshape(-1, 3, 3)]
        parts += [np.asarray(f.vertices)[np.asarray(f.faces)] for f in self.fixtures]
        return np.concatenate(parts, axis=0)

    def describe(self) -> str:
        """Short text for assertion messages (enough to rebuild the scene)."""
        return (
            f"kinds={self.kinds} target={np.round(self.target, 6).tolist()} "
            f"holes={[np.round(h, 6).tolist() for h in self.target_holes]} "
            f"lo={np.round(self.lo, 6).tolist()} hi={np.round(self.hi, 6).tolist()} "
            f"soup={np.round(self.soup, 6).tolist() if len(self.soup) <= 40 else len(self.soup)} "
            f"fixtures={[np.round(f.bounds, 6).tolist() for f in self.fixtures]}"
        )


# ------------------------------------------------------------------ polygons (2-D)

def _floats(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def convex_polygon_2d(draw, r_lo: float = 0.3, r_hi: float = 1.0) -> np.ndarray:
    """(n, 2) convex polygon, CCW: an ellipse sampled at jittered angles, rotated."""
    n = draw(st.integers(3, 8))
    a = draw(_floats(r_lo, r_hi))
    b = a * draw(_floats(0.4, 1.0))
    jit = np.array(draw(st.lists(_floats(-0.3, 0.3), min_size=n, max_size=n)))
    ang = 2 * np.pi * (np.arange(n) + jit) / n
    rot = draw(_floats(0, np.pi))
    pts = np.stack([a * np.cos(ang), b * np.sin(ang)], axis=1)
    c, s = np.cos(rot), np.sin(rot)
    return pts @ np.array([[c, s], [-s, c]])


@st.composite
def star_polygon_2d(draw, r_lo: float = 0.3, r_hi: float = 1.0) -> np.ndarray:
    """(n, 2) star-shaped (generally non-convex) polygon about the origin, CCW.

    Vertex radii lie in [0.5, 1] x R and angular gaps are below 96 degrees, so the disk of
    radius 0.33 R is inside it (room for a hole of radius 0.25 R).
    """
    n = draw(st.integers(6, 10))
    big = draw(_floats(r_lo, r_hi))
    radii = big * np.array(draw(st.lists(_floats(0.5, 1.0), min_size=n, max_size=n)))
    jit = np.array(draw(st.lists(_floats(-0.3, 0.3), min_size=n, max_size=n)))
    ang = 2 * np.pi * (np.arange(n) + jit) / n
    return np.stack([radii * np.cos(ang), radii * np.sin(ang)], axis=1)


def _inner_radius(poly: np.ndarray) -> float:
    """Radius of a disk about the origin inside a polygon star-shaped about the origin."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    e = b - a
    # distance from the origin to each edge's line
    d = np.abs(a[:, 0] * e[:, 1] - a[:, 1] * e[:, 0]) / np.linalg.norm(e, axis=1)
    return float(d.min())


@st.composite
def polygon_with_optional_hole(draw, r_lo=0.3, r_hi=1.0, hole_p=0.5, force_hole=False):
    """(outer (n, 2) CCW, holes list of (m, 2) CW)."""
    outer = draw(st.one_of(convex_polygon_2d(r_lo, r_hi), star_polygon_2d(r_lo, r_hi)))
    holes = []
    if force_hole or draw(st.floats(0, 1)) < hole_p:
        r_in = _inner_radius(outer)
        frac = draw(_floats(0.35, 0.8))
        hole = draw(convex_polygon_2d(0.5, 1.0))
        hole = hole / np.abs(hole).max() * 0.7 * r_in * frac
        holes.append(hole[::-1])
    return outer, holes


@st.composite
def polygon_with_holes(draw, r_lo=0.6, r_hi=1.0):
    """(outer (n, 2) CCW, holes: 1 to 4 disjoint holes (m, 2) CW strictly inside it), the
    outer polygon convex or star-shaped, each hole convex or star-shaped (non-convex)."""
    outer = draw(st.one_of(convex_polygon_2d(r_lo, r_hi), star_polygon_2d(r_lo, r_hi)))
    r_in = _inner_radius(outer)
    k = draw(st.integers(1, 4))
    phase = draw(_floats(0, 2 * np.pi))
    dist = 0.0 if k == 1 else 0.5 * r_in
    # holes of radius below this stay inside the disk of radius r_in and apart
    room = 0.8 * r_in if k == 1 else 0.8 * min(0.5 * r_in, dist * np.sin(np.pi / k))
    holes = []
    for i in range(k):
        shape = draw(st.one_of(convex_polygon_2d(0.5, 1.0), star_polygon_2d(0.5, 1.0)))
        shape = shape / np.linalg.norm(shape, axis=1).max() * room * draw(_floats(0.5, 1.0))
        a = phase + 2 * np.pi * i / k
        holes.append((shape + dist * np.array([np.cos(a), np.sin(a)]))[::-1])
    return outer, holes


def triangulate_2d(outer: np.ndarray, holes: list[np.ndarray]) -> np.ndarray:
    """(t, 3) vertex indices into ``vstack([outer, *holes])``, all CCW."""
    verts = np.concatenate([outer, *holes], axis=0).astype(np.float64)
    rings = np.cumsum([len(outer)] + [len(h) for h in holes]).astype(np.uint32)
    idx = np.asarray(mapbox_earcut.triangulate_float64(verts, rings)).reshape(-1, 3)
    p = verts[idx]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (
        p[:, 1, 1] - p[:, 0, 1]
    ) * (p[:, 2, 0] - p[:, 0, 0])
    idx[cross < 0] = idx[cross < 0][:, ::-1]
    return idx


# ------------------------------------------------------------------ placement (3-D)

def _rotation(draw, max_tilt: float) -> np.ndarray:
    """Rotation taking +z to a direction within ``max_tilt`` radians of +z (random spin)."""
    tilt = draw(_floats(0.0, max_tilt))
    az = draw(_floats(0.0, 2 * np.pi))
    spin = draw(_floats(0.0, 2 * np.pi))
    Rz1 = trimesh.transformations.rotation_matrix(spin, [0, 0, 1])[:3, :3]
    axis = [np.cos(az), np.sin(az), 0.0]
    Rt = trimesh.transformations.rotation_matrix(tilt, axis)[:3, :3]
    return Rt @ Rz1


def _polygon_triangles(outer2, holes2, R, t) -> np.ndarray:
    verts2 = np.concatenate([outer2, *holes2], axis=0)
    idx = triangulate_2d(outer2, holes2)
    v3 = np.column_stack([verts2, np.zeros(len(verts2))]) @ R.T + t
    return v3[idx]


@st.composite
def occluder(draw, kind: str):
    """(triangles (t, 3, 3) in the target frame, fixture mesh or None)."""
    if kind in ("convex", "nonconvex"):
        poly = draw(convex_polygon_2d(0.2, 1.2) if kind == "convex" else star_polygon_2d(0.3, 1.3))
        R = _rotation(draw, np.pi / 2.5)
        c = np.array([draw(_floats(-2, 2)), draw(_floats(-2, 2)), draw(_floats(0.15, 2.0))])
        tris = _polygon_triangles(poly, [], R, c)
        low = tris[..., 2].min()
        if low < 0.05:  # keep floating occluders clear of the target plane
            tris[..., 2] += 0.05 - low
        return tris, None
    if kind == "holed":
        outer, holes = draw(polygon_with_optional_hole(1.5, 3.0, force_hole=True))
        R = _rotation(draw, np.pi / 8)
        c = np.array([draw(_floats(-0.6, 0.6)), draw(_floats(-0.6, 0.6)), draw(_floats(0.4, 1.5))])
        tris = _polygon_triangles(outer, holes, R, c)
        low = tris[..., 2].min()
        if low < 0.05:
            tris[..., 2] += 0.05 - low
        return tris, None
    if kind == "touching":
        # a polygon standing on z = 0 along a line at distance d >= 1.05 from the origin
        if draw(st.booleans()):
            poly = draw(convex_polygon_2d(0.3, 1.0))
            poly = poly - [0.0, poly[:, 1].min()]  # touches z = 0 at its lowest vertex
        else:  # a trapezoid standing on its bottom edge
            w0, w1, w2 = draw(_floats(0.2, 1.0)), draw(_floats(0.1, 1.0)), draw(_floats(0.1, 1.0))
            h = draw(_floats(0.3, 1.2))
            poly = np.array([[-w0, 0.0], [w0, 0.0], [w1, h], [-w2, h]])
        lean = draw(_floats(-np.pi / 3, np.pi / 3))
        az = draw(_floats(0, 2 * np.pi))
        d = draw(_floats(1.05, 2.5))
        # local (x, y) -> x along the line, y up (leaning by ``lean`` about the line)
        along = np.array([-np.sin(az), np.cos(az), 0.0])
        out = np.array([np.cos(az), np.sin(az), 0.0])
        up = np.cos(lean) * np.array([0, 0, 1.0]) + np.sin(lean) * out
        R = np.column_stack([along, up, np.cross(along, up)])
        tris = _polygon_triangles(poly, [], R, d * out)
        return tris, None
    if kind == "straddling":
        poly = draw(convex_polygon_2d(0.3, 1.0))
        R = _rotation(draw, np.pi / 2)
        R = trimesh.transformations.rotation_matrix(np.pi / 2 - 0.2, [1, 0, 0])[:3, :3] @ R
        az = draw(_floats(0, 2 * np.pi))
        rad = float(np.abs(poly).max())
        d = draw(_floats(1.1 + rad, 2.8 + rad))
        c = np.array([d * np.cos(az), d * np.sin(az), draw(_floats(-0.3, 0.3))])
        tris = _polygon_triangles(poly, [], R, c)
        return tris, None
    if kind == "soup":
        k = draw(st.integers(1, 4))
        c = np.array([draw(_floats(-2, 2)), draw(_floats(-2, 2)), draw(_floats(0.3, 2.0))])
        offs = np.array(draw(st.lists(_floats(-0.6, 0.6), min_size=9 * k, max_size=9 * k)))
        tris = c + offs.reshape(k, 3, 3)
        # drop slivers (near-degenerate triangles are not what this scene is about)
        area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
        tris = tris[area > 0.02]
        low = tris[..., 2].min() if len(tris) else 1.0
        if low < 0.05:
            tris[..., 2] += 0.05 - low
        return tris, None
    if kind == "box":
        ext = np.array([draw(_floats(0.2, 1.0)) for _ in range(3)])
        c = np.array([draw(_floats(-2.5, 2.5)), draw(_floats(-2.5, 2.5)), draw(_floats(0.2, 2.0))])
        c[2] = max(c[2], ext[2] / 2 + 0.05)
        box = trimesh.creation.box(extents=ext)
        box.apply_transform(trimesh.transformations.rotation_matrix(draw(_floats(0, np.pi)), [0, 0, 1]))
        box.apply_translation(c)
        return np.zeros((0, 3, 3)), box
    raise ValueError(kind)


KINDS = ("convex", "nonconvex", "holed", "touching", "straddling", "soup", "box")


@st.composite
def scenes(draw, kinds=KINDS, max_occluders: int = 4, allow_rotation: bool = True,
           holes: str = "optional") -> Scene:
    """A random scene: a target, 1..max_occluders occluders, a workspace box around them.
    ``holes``: the target has a convex hole with probability 0.3 (``"optional"``) or 1 to 4
    holes, convex or not (``"several"``, :func:`polygon_with_holes`)."""
    if holes == "several":
        outer, holes_2d = draw(polygon_with_holes(0.6, 1.0))
    else:
        outer, holes_2d = draw(polygon_with_optional_hole(0.6, 1.0, hole_p=0.3))
    chosen = draw(st.lists(st.sampled_from(kinds), min_size=1, max_size=max_occluders))
    soups, fixtures = [], []
    for k in chosen:
        tris, fix = draw(occluder(k))
        if len(tris):
            soups.append(tris)
        if fix is not None:
            fixtures.append(fix)
    if holes == "several":
        # small occluders over the holes, some of which a viewpoint sees wholly against a
        # hole (they hide nothing of the target from there)
        for h in holes_2d[:draw(st.integers(1, len(holes_2d)))]:
            centre, size = h.mean(axis=0), float(np.linalg.norm(h - h.mean(axis=0), axis=1).min())
            poly = draw(convex_polygon_2d(0.2, 0.6)) * size
            R = _rotation(draw, np.pi / 3)
            c = np.array([*(centre + size * np.array([draw(_floats(-0.5, 0.5)) for _ in range(2)])),
                          draw(_floats(0.1, 1.0))])
            tris = _polygon_triangles(poly, [], R, c)
            low = tris[..., 2].min()
            if low < 0.05:
                tris[..., 2] += 0.05 - low
            soups.append(tris)
    soup = np.concatenate(soups, axis=0) if soups else np.zeros((0, 3, 3))
    if len(soup) == 0 and not fixtures:
        # every soup triangle was a sliver: fall back to one floating square
        soup = np.array([[[0.5, 0.5, 1.0], [1.5, 0.5, 1.0], [1.5, 1.5, 1.0]],
                         [[0.5, 0.5, 1.0], [1.5, 1.5, 1.0], [0.5, 1.5, 1.0]]])
    target = np.column_stack([outer, np.zeros(len(outer))])
    t_holes = [np.column_stack([h, np.zeros(len(h))]) for h in holes_2d]
    normal = np.array([0.0, 0.0, 1.0])

    R, t = np.eye(3), np.zeros(3)
    if allow_rotation and draw(st.booleans()):
        q = np.array([draw(_floats(-1, 1)) for _ in range(4)])
        if np.linalg.norm(q) > 0.1:
            q /= np.linalg.norm(q)
            R = trimesh.transformations.quaternion_matrix(q)[:3, :3]
        t = np.array([draw(_floats(-5, 5)) for _ in range(3)])

    def move(p):
        return np.asarray(p, dtype=np.float64) @ R.T + t

    target = move(target)
    t_holes = [move(h) for h in t_holes]
    normal = R @ normal
    soup = move(soup.reshape(-1, 3)).reshape(-1, 3, 3)
    for f in fixtures:
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = R, t
        f.apply_transform(M)

    pts = [target.reshape(-1, 3), soup.reshape(-1, 3)] + [np.asarray(f.vertices) for f in fixtures]
    allp = np.concatenate(pts, axis=0)
    margin = draw(_floats(0.8, 2.0))
    lo = allp.min(axis=0) - margin
    hi = allp.max(axis=0) + margin
    return Scene(target, t_holes, normal, soup, fixtures, lo, hi, chosen)
