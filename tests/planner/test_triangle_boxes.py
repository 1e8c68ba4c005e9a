"""The box index of the exact point test (``planner.silhouette.TriangleBoxes``): a query
must return exactly the triangles a brute-force test over every triangle's box returns, and,
given a convex body's face normals, every triangle that meets the body (found by the
separating-axis test on every triangle, ``planner.silhouette._pyramid_hits``)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.silhouette import BOX_BLOCK, TriangleBoxes, _pyramid_faces, _pyramid_hits


def _triangles(rng: np.random.Generator, m: int) -> np.ndarray:
    """m random triangles (m, 3, 3) of sizes from 0.01 to 2 in a box of side 10, and some
    degenerate ones (a repeated vertex)."""
    c = rng.uniform(0, 10, size=(m, 1, 3))
    tri = c + rng.normal(size=(m, 3, 3)) * rng.uniform(0.01, 2, size=(m, 1, 1))
    tri[: m // 10, 2] = tri[: m // 10, 1]
    return tri


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(0, 5 * BOX_BLOCK + 3))
def test_box_queries_return_what_every_triangle_box_returns(seed, m):
    rng = np.random.default_rng(seed)
    tri = _triangles(rng, m)
    boxes = TriangleBoxes.of(tri)
    lo_all, hi_all = tri.min(axis=1), tri.max(axis=1)
    for _ in range(10):
        a, b = rng.uniform(-1, 11, size=(2, 3))
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        want = np.flatnonzero(((hi_all >= lo) & (lo_all <= hi)).all(axis=1))
        np.testing.assert_array_equal(boxes.meeting(lo, hi), want)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1))
def test_pyramid_queries_keep_every_triangle_the_pyramid_meets(seed):
    """A long thin pyramid (a viewing pyramid at a grazing angle): the query by its box and
    face normals keeps every triangle the exact test finds meeting it, and leaves out some
    that its box holds but it misses."""
    rng = np.random.default_rng(seed)
    tri = _triangles(rng, 600)
    boxes = TriangleBoxes.of(tri)
    base = rng.uniform(0, 10, size=3) + rng.normal(size=(3, 3)) * 0.3
    apex = rng.uniform(0, 10, size=3)
    verts = np.vstack([base, apex])
    axes = _pyramid_faces(base, apex)
    proj = verts @ axes.T
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    kept = boxes.meeting(lo, hi, axes, proj.min(axis=0), proj.max(axis=0))
    in_box = boxes.meeting(lo, hi)
    assert set(kept) <= set(in_box)
    t = tri[in_box]
    t_e = np.roll(t, -1, axis=1) - t
    hits = in_box[_pyramid_hits(base, apex, t, t_e, np.cross(t_e[:, 0], t_e[:, 1]))]
    assert set(hits) <= set(kept)


def test_a_thin_diagonal_pyramid_leaves_out_most_of_its_box():
    """Triangles filling a cube, and a needle of a pyramid along its diagonal: its box is the
    whole cube, its slabs hold a small share of the triangles."""
    rng = np.random.default_rng(3)
    tri = rng.uniform(0, 10, size=(4000, 1, 3)) + rng.normal(size=(4000, 3, 3)) * 0.05
    boxes = TriangleBoxes.of(tri)
    base = np.array([[0.0, 0.0, 0.1], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    apex = np.array([10.0, 10.0, 10.0])
    verts = np.vstack([base, apex])
    axes = _pyramid_faces(base, apex)
    proj = verts @ axes.T
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    assert len(boxes.meeting(lo, hi)) > 3900
    assert len(boxes.meeting(lo, hi, axes, proj.min(axis=0), proj.max(axis=0))) < 400
