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
