"""Convex nodes made from points (``planner.csg.hull_node``: a silhouette face's slab) and
the vertex search started from candidate interior points (``planner.convex.
polytope_vertices``), against manifold3d's own hull and plane trims (other code) and
against the search without a hint."""

from __future__ import annotations

import manifold3d
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from planner.convex import box_halfspaces, polytope_vertices, sets_inside
from planner.csg import hull_node


def _front(lo: np.ndarray, hi: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """A plan's ``front``: the box's six half-spaces and ``normal · x >= offset``."""
    return np.vstack([box_halfspaces(lo, hi), np.concatenate([-normal, [-offset]])])


def _reference(points: np.ndarray, front: np.ndarray) -> manifold3d.Manifold:
    """The hull of the points trimmed by every half-space ``n · x <= d`` of ``front``, by
    manifold3d (``trim_by_plane`` keeps the side the normal points to)."""
    m = manifold3d.Manifold.hull_points(np.ascontiguousarray(points))
    for n, d in zip(front[:, :3], front[:, 3]):
        m = m.trim_by_plane(tuple(-n), float(-d))
    return m


@settings(max_examples=60, derandomize=True, deadline=None, database=None)
@given(seed=st.integers(0, 2**16), thin=st.booleans(), cut=st.sampled_from(["none", "plane", "box", "both"]))
def test_hull_node_is_the_hull_clipped_to_the_front(seed: int, thin: bool, cut: str) -> None:
    """A random convex polygon grown by a small cube (a slab, as the silhouette faces get)
    or a random point cloud, and a front that leaves it whole, cuts it by its plane, by a
    box corner, or both: the node's volume is manifold3d's hull trimmed by the same planes
    (to 1e-9 of it), its vertices lie in the front (within the tolerance), and its rows
    hold its vertices; an empty cut gives None."""
    rng = np.random.default_rng(seed)
    if thin:
        a = np.sort(rng.uniform(0, 2 * np.pi, size=rng.integers(3, 7)))
        frame = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        poly = (np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)]) * rng.uniform(0.2, 1.0)) @ frame.T
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
        points = (poly[:, None, :] + 1e-3 * corners[None]).reshape(-1, 3)
    else:
        points = rng.normal(size=(rng.integers(8, 40), 3))
    lo, hi = points.min(axis=0), points.max(axis=0)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    offset = float((points @ normal).min()) - 1.0
    if cut in ("plane", "both"):
        offset = float(np.quantile(points @ normal, rng.uniform(0.2, 0.8)))
    box_lo, box_hi = lo - 1.0, hi + 1.0
    if cut in ("box", "both"):
        box_hi = lo + rng.uniform(0.3, 0.9, size=3) * (hi - lo)
    front = _front(box_lo, box_hi, normal, offset)
    tol = 1e-12
    node = hull_node(points, front, tol)
    ref = _reference(points, front)
    if node is None:
        assert ref.volume() <= 1e-9 * ConvexHull(points).volume
        return
    assert node.op == "convex" and node.verts is not None and node.rows is not None
    vol = ConvexHull(node.verts).volume
    assert abs(vol - ref.volume()) <= 1e-9 * max(ref.volume(), 1e-300)
    assert (node.verts @ front[:, :3].T - front[:, 3]).max() <= 1e-9
    assert (node.verts @ node.rows[:, :3].T - node.rows[:, 3]).max() <= 1e-9
    assert np.all(node.lo == node.verts.min(axis=0)) and np.all(node.hi == node.verts.max(axis=0))
    if cut == "none":
        assert abs(vol - ConvexHull(points).volume) <= 1e-12 * vol


@settings(max_examples=40, derandomize=True, deadline=None, database=None)
@given(seed=st.integers(0, 2**16))
def test_candidate_hints_give_the_same_polytope(seed: int) -> None:
    """``polytope_vertices`` given candidate interior points (h, 3), only some of them
    inside, finds the polytope it finds with no hint: the same hull volume (to 1e-9)."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(30, 3))
    hull = ConvexHull(pts)
    rows = np.vstack([np.column_stack([hull.equations[:, :3], -hull.equations[:, 3]]),
                      box_halfspaces(pts.min(axis=0) - 1, pts.max(axis=0) + 1)])
    outside = pts.max(axis=0) + rng.uniform(0.5, 2.0, size=(3, 3))
    inside = pts.mean(axis=0) + 0.01 * rng.normal(size=(2, 3))
    cand = np.vstack([outside, inside])[rng.permutation(5)]
    got = polytope_vertices(rows, 1e-12, cand)
    plain = polytope_vertices(rows, 1e-12)
    assert got is not None and plain is not None
    assert abs(ConvexHull(got).volume - ConvexHull(plain).volume) <= 1e-9 * hull.volume
    assert abs(ConvexHull(got).volume - hull.volume) <= 1e-9 * hull.volume
    # candidates all outside: the search without one, same polytope
    none_inside = polytope_vertices(rows, 1e-12, outside)
    assert none_inside is not None and abs(ConvexHull(none_inside).volume - hull.volume) <= 1e-9 * hull.volume


@settings(max_examples=40, derandomize=True, deadline=None, database=None)
@given(seed=st.integers(0, 2**16), block=st.sampled_from([None, 1, 7, 10**6]))
def test_sets_inside_is_every_point_of_a_set_inside_every_half_space(seed: int, block: int | None) -> None:
    """Random point sets of 1-9 points around a random box's walls, a random subset of them
    asked, and the box's six half-spaces: a set is reported inside exactly when each of its
    points is within the tolerance of every half-space, counted point by point here; blocks
    of any size change nothing."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 0, 3)
    hi = lo + rng.uniform(0.5, 2, 3)
    rows = box_halfspaces(lo, hi)
    count = rng.integers(1, 10, size=60)
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    # most points inside; some sets get one point just outside, some one within tol of a wall
    points = rng.uniform(lo, hi, size=(int(count.sum()), 3))
    tol = 1e-9
    for i in rng.choice(60, 25, replace=False):
        j = first[i] + rng.integers(count[i])
        ax = rng.integers(3)
        points[j, ax] = hi[ax] + rng.choice([-0.5, 0.5, 2.0]) * tol * rng.choice([1, 1e3])
    sets = np.sort(rng.choice(60, 40, replace=False))
    want = np.array([all(float(p @ r[:3] - r[3]) <= tol for p in points[first[i]:first[i] + count[i]] for r in rows)
                     for i in sets])
    got = sets_inside(points, first, count, sets, rows, tol, block)
    assert got.dtype == bool and got.shape == (len(sets),)
    assert want.any() and not want.all()
    assert np.array_equal(got, want)
