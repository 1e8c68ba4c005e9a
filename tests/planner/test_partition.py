"""Convex partitions of polygons and faces (``planner.polygon.partition_2d``,
``planner.part.face_convex_pieces``): every target piece and every occluding piece
multiplies a plan's regions, so the partition must be exact (its pieces convex, disjoint,
covering the polygon) and small. Checked with shapely, which shares no code with the
partition beyond reading the polygon."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

import planner
from planner.part import face_convex_pieces
from planner.polygon import delaunay_2d, merge_convex, partition_2d, plane_frame, signed_area_2d, triangulate_2d
from tests import MESH_DIR
from tests.planner.helpers import real_part


def _check_partition(poly: Polygon, pieces: list[np.ndarray]) -> None:
    """``pieces`` (each (k, 2)) are convex, counter-clockwise, meet only on their edges and
    cover ``poly``."""
    scale = poly.area
    for p in pieces:
        assert signed_area_2d(p) > 0
        assert Polygon(p).area == pytest.approx(Polygon(p).convex_hull.area, rel=1e-9)
    shapes = [Polygon(p) for p in pieces]
    assert sum(s.area for s in shapes) == pytest.approx(poly.area, rel=1e-9)
    assert shapely.union_all(shapes).symmetric_difference(poly).area <= 1e-9 * scale
    for i in range(len(shapes)):
        for j in range(i + 1, len(shapes)):
            assert shapes[i].intersection(shapes[j]).area <= 1e-9 * scale


@st.composite
def star_polygons(draw):
    """A star-shaped polygon of 6-40 vertices (radii 0.3-1 at increasing angles), with a
    small square hole at its centre or none."""
    n = draw(st.integers(6, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    ang = ang[np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]])) > 1e-3]
    r = rng.uniform(0.3, 1.0, len(ang))
    outer = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    holes = []
    if draw(st.booleans()):
        holes.append(np.array([[-0.1, -0.1], [-0.1, 0.1], [0.1, 0.1], [0.1, -0.1]]))  # clockwise
    return outer, holes


@settings(max_examples=60, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(case=star_polygons())
def test_partition_is_exact_and_no_larger_than_ear_clipping(case):
    """Random star polygons, with a hole or without: the pieces are an exact convex
    partition, and never more than the Hertel-Mehlhorn merge of the ear-clipping
    triangulation gives."""
    outer, holes = case
    poly = Polygon(outer, holes)
    # (a hole that reaches out of a star's narrow waist: not a polygon with a hole)
    assume(poly.is_valid and (not holes or Polygon(outer).contains(Polygon(holes[0]))))
    verts, cycles = partition_2d(outer, holes)
    _check_partition(poly, [verts[c] for c in cycles])
    ear = merge_convex(verts, triangulate_2d(outer, holes))
    assert len(cycles) <= len(ear)


def test_a_cad_face_is_partitioned_from_its_loop_not_its_slivers():
    """``fandisk.obj``'s largest recessed face (one loop of 37 vertices, 17 of them
    reflex): its own triangles merge into 27 pieces, its loop into 12; the pieces cover the
    face exactly and its target has them."""
    part = real_part("fandisk.obj")
    face = part.faces[70]
    assert len(face.loops) == 1 and len(face.loops[0]) == 37
    pieces = face_convex_pieces(part, face)
    assert len(pieces) == 12
    frame = plane_frame(face.normal, face.centroid)
    assert np.abs(frame.height(np.vstack(pieces))).max() <= 1e-9 * float(np.ptp(part.bounds, axis=0).max())
    outline = Polygon(frame.to_2d(face.loops[0]))
    if signed_area_2d(frame.to_2d(face.loops[0])) < 0:
        outline = Polygon(frame.to_2d(face.loops[0])[::-1])
    _check_partition(outline, [frame.to_2d(p) for p in pieces])
    assert len(planner.Target.from_face(part, face.id).pieces) == 12


def test_a_ring_that_crosses_itself_has_no_delaunay_partition():
    """A bow tie is not a valid polygon: :func:`delaunay_2d` gives None (and
    ``face_convex_pieces`` keeps a face's own triangles), rather than triangles of some
    other polygon that shapely would mend it into."""
    bowtie = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    assert delaunay_2d(bowtie, []) is None


def _reflex_by_shapely(poly: Polygon) -> int:
    """Reflex vertices of ``poly`` counted without cross products: a vertex is reflex when a
    point just off it along the bisector of its two edges lies outside the polygon."""
    count = 0
    for ring in [poly.exterior, *poly.interiors]:
        p = np.asarray(ring.coords)[:-1]
        for i in range(len(p)):
            ua, ub = p[i - 1] - p[i], p[(i + 1) % len(p)] - p[i]
            ua, ub = ua / np.linalg.norm(ua), ub / np.linalg.norm(ub)
            if abs(ua[0] * ub[1] - ua[1] * ub[0]) < 1e-9:  # straight: neither
                continue
            probe = p[i] + 1e-6 * (ua + ub) / np.linalg.norm(ua + ub)
            count += not poly.contains(shapely.Point(probe))
    return count


@settings(max_examples=40, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(case=star_polygons())
def test_pieces_lower_bound_is_the_reflex_bound_and_holds(case):
    """``planner.faces.pieces_lower_bound`` of the top face of a drawn star prism (with a
    hole or without) is ``ceil(r / 2) + 1 - h`` for the ``r`` reflex vertices that shapely
    finds, and no more than the face's convex pieces (``face_convex_pieces``)."""
    import trimesh

    from planner.faces import pieces_lower_bound

    outer, holes = case
    poly = Polygon(outer, holes)
    assume(poly.is_valid and (not holes or Polygon(outer).contains(Polygon(holes[0]))))
    part = planner.load_part(trimesh.creation.extrude_polygon(shapely.geometry.polygon.orient(poly), 0.3),
                             name="star")
    top = max((f for f in part.faces if f.normal[2] > 0.999), key=lambda f: f.area)
    assert len(top.loops) == 1 + len(holes)
    bound = pieces_lower_bound([top])
    assert bound == max(1, -(-_reflex_by_shapely(poly) // 2) + 1 - len(holes))
    assert bound <= len(face_convex_pieces(part, top))


@pytest.mark.parametrize("name", sorted(p.name for p in MESH_DIR.iterdir()
                                        if p.suffix.lower() in (".stl", ".obj", ".ply", ".step")))
def test_pieces_lower_bound_holds_on_every_face(name: str) -> None:
    """On every face of every test mesh the bound is no more than the convex pieces the
    face gets, and on a face's list it is the sum of the faces' bounds."""
    from planner.faces import pieces_lower_bound

    part = real_part(name)
    faces = [f for f in part.faces if len(f.triangles) > 1]
    bounds = [pieces_lower_bound([f]) for f in faces]
    pieces = [len(face_convex_pieces(part, f)) for f in faces]
    over = [(f.id, b, p) for f, b, p in zip(faces, bounds, pieces) if b > p]
    assert not over, f"bound above the pieces (face, bound, pieces): {over[:5]}"
    assert pieces_lower_bound(part.faces) == sum(bounds) + len(part.faces) - len(faces)
