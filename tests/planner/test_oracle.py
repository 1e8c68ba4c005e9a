"""Self-tests of the independent oracle (tests/oracle.py) on scenes with hand-known answers.

The reference answers here come from closed-form reasoning, not from the planner: for
axis-aligned rectangles in planes parallel to the target plane ``z = 0``, the viewing
pyramid from ``p`` cut at height ``z_o`` is the target scaled about ``p``'s foot by
``lam = 1 - z_o / z_p``, so occlusion reduces to rectangle overlap/containment.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from tests import oracle

Z = np.array([0.0, 0.0, 1.0])
O3 = np.zeros(3)


def rect(x0, y0, x1, y1, z=0.0) -> np.ndarray:
    """(4, 3) counter-clockwise (seen from +z) rectangle."""
    return np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=float)


def quad_tris(q: np.ndarray) -> np.ndarray:
    """(2, 3, 3) triangles of a planar convex quad (4, 3)."""
    return np.array([[q[0], q[1], q[2]], [q[0], q[2], q[3]]])


def frame_tris(outer, inner, z) -> np.ndarray:
    """(8, 3, 3) triangles of the axis-aligned rectangle ``outer`` minus ``inner`` at z."""
    (X0, Y0, X1, Y1), (x0, y0, x1, y1) = outer, inner
    quads = [
        rect(X0, Y0, X1, y0, z),
        rect(X0, y1, X1, Y1, z),
        rect(X0, y0, x0, y1, z),
        rect(x1, y0, X1, y1, z),
    ]
    return np.concatenate([quad_tris(q) for q in quads])


def rect_occluded(p, target, occ, z_o, target_hole=None, occ_hole=None, tol=1e-6):
    """Closed-form occlusion for one rectangular occluder at height z_o.

    ``target``/``occ``/holes are (x0, y0, x1, y1); at most one of the two holes is given.
    Returns (occluded: bool, ambiguous: bool) where ambiguous marks points within ``tol`` of
    a decision boundary (margin in length units at the occluder's height).
    """
    x, y, zp = p
    if zp <= z_o + tol:
        return False, abs(zp - z_o) <= tol
    lam = 1.0 - z_o / zp

    def scale(r):
        return (
            x + lam * (r[0] - x),
            y + lam * (r[1] - y),
            x + lam * (r[2] - x),
            y + lam * (r[3] - y),
        )

    a = scale(target)
    inter = (max(a[0], occ[0]), max(a[1], occ[1]), min(a[2], occ[2]), min(a[3], occ[3]))
    m1 = min(inter[2] - inter[0], inter[3] - inter[1])
    if m1 <= 0:
        return False, abs(m1) <= tol
    hole = scale(target_hole) if target_hole is not None else occ_hole
    if hole is None:
        return True, m1 <= tol
    m2 = min(inter[0] - hole[0], inter[1] - hole[1], hole[2] - inter[2], hole[3] - inter[3])
    return m2 < 0, m1 <= tol or abs(m2) <= tol


def classify(points, polygon, triangles, holes=(), density=12, exact=True):
    samples = oracle.target_samples(polygon, holes, density)
    loops = [polygon, *holes] if exact else None
    return oracle.sees_whole_target(points, samples, triangles, Z, polygon[0], target_loops=loops)


def random_points(rng, n, lo, hi):
    return rng.uniform(lo, hi, size=(n, 3))


# ---------------------------------------------------------------------------------------
# target sampling
# ---------------------------------------------------------------------------------------


def test_target_samples_contain_vertices_edges_and_interior():
    poly = rect(0, 0, 2, 1)
    hole = rect(0.5, 0.25, 1.0, 0.75)[::-1]
    s = oracle.target_samples(poly, [hole], density=20)
    for v in np.concatenate([poly, hole]):
        assert np.any(np.all(s == v, axis=1)), f"vertex {v} not sampled exactly"
    assert np.allclose(s[:, 2], 0.0)
    inside_outer = (s[:, 0] >= -1e-12) & (s[:, 0] <= 2 + 1e-12) & (s[:, 1] >= -1e-12) & (
        s[:, 1] <= 1 + 1e-12
    )
    assert inside_outer.all()
    strictly_in_hole = (s[:, 0] > 0.5 + 1e-9) & (s[:, 0] < 1.0 - 1e-9) & (
        s[:, 1] > 0.25 + 1e-9
    ) & (s[:, 1] < 0.75 - 1e-9)
    assert not strictly_in_hole.any(), "samples inside the hole"
    on_bottom_edge = np.abs(s[:, 1]) < 1e-12
    assert on_bottom_edge.sum() >= 20  # edge length 2, spacing 0.1
    on_hole_edge = (np.abs(s[:, 0] - 0.5) < 1e-12) & (s[:, 1] > 0.25) & (s[:, 1] < 0.75)
    assert on_hole_edge.sum() >= 3
    interior = (s[:, 0] > 0.01) & (s[:, 0] < 1.99) & (s[:, 1] > 0.01) & (s[:, 1] < 0.99)
    # about (area 2 - 0.25) / 0.1**2 interior grid points
    assert 150 < interior.sum() < 200


def test_target_samples_tilted_polygon_stays_in_plane():
    rng = np.random.default_rng(3)
    rot = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
    poly = rect(0, 0, 1, 1) @ rot.T + [1.0, 2.0, 3.0]
    s = oracle.target_samples(poly, density=10)
    n = oracle.polygon_normal(poly)
    assert np.allclose(n, rot @ Z)
    assert np.abs((s - poly[0]) @ n).max() < 1e-12


def test_points_in_polygon_nonconvex_with_hole():
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    hole = np.array([[0.2, 0.2], [0.6, 0.2], [0.6, 0.6], [0.2, 0.6]])
    pts = np.array([[0.5, 1.5], [1.5, 1.5], [1.5, 0.5], [0.4, 0.4], [0.8, 0.8], [3, 3]])
    got = oracle.points_in_polygon_2d(pts, [L, hole])
    assert got.tolist() == [True, False, True, False, True, False]


# ---------------------------------------------------------------------------------------
# segment-triangle test
# ---------------------------------------------------------------------------------------


def test_segment_triangle_basic_and_end_rule():
    tri = np.array([[[0, 0, 1], [1, 0, 1], [0, 1, 1]]], float)
    o = np.array([0.2, 0.2, 2.0])
    ends = np.array(
        [
            [0.2, 0.2, 0.0],  # crosses the triangle
            [0.2, 0.2, 1.5],  # stops before it
            [0.9, 0.9, 0.0],  # passes beside it
            [0.2, 0.2, 1.0],  # ends on it: within eps of the end -> not blocking
            [0.5, 0.5, 0.0],  # through the hypotenuse edge (touching counts)
        ]
    )
    got = oracle.segments_hit_triangles(o, ends, tri, end_eps=1e-9)
    assert got.tolist() == [True, False, False, False, True]


def test_segment_through_shared_edge_hits_closed_mesh():
    box = trimesh.creation.box(extents=[1, 1, 1])
    tris = box.vertices[box.faces]
    rng = np.random.default_rng(0)
    # segments crossing the box through face diagonals (shared edges of two triangles)
    o = np.array([0.0, 0.0, 3.0])
    ends = np.array([[t, t, -3.0] for t in rng.uniform(-0.1, 0.1, 50)])
    ends[:, 0] = -ends[:, 1]
    assert oracle.segments_hit_triangles(o, ends, tris, 1e-9).all()


# ---------------------------------------------------------------------------------------
# sees_whole_target against closed forms
# ---------------------------------------------------------------------------------------


def check_against_closed_form(points, got, truth_fn, min_each=50):
    truth, amb = zip(*(truth_fn(p) for p in points))
    truth = ~np.array(truth)  # visible = not occluded
    amb = np.array(amb)
    bad = np.nonzero((truth != got) & ~amb)[0]
    assert len(bad) == 0, f"{len(bad)} disagreements, e.g. {points[bad[:5]].tolist()} " \
        f"expected visible={truth[bad[:5]].tolist()}"
    # the scene must have both answers, or the test proves little
    assert (truth & ~amb).sum() >= min_each and (~truth & ~amb).sum() >= min_each


@pytest.mark.parametrize("exact", [True, False])
def test_square_occluder_off_to_the_side(exact):
    target = (0, 0, 1, 1)
    occ = (2, 0, 3, 1)
    T = rect(*target)
    tris = quad_tris(rect(*occ, z=1.0))
    rng = np.random.default_rng(1)
    pts = random_points(rng, 1500, [-2, -2, 0.01], [5, 3, 4])
    got = classify(pts, T, tris, exact=exact)
    # points right above the target are visible
    above = pts[(pts[:, 0] > 0) & (pts[:, 0] < 1) & (pts[:, 1] > 0) & (pts[:, 1] < 1)]
    assert len(above) > 20 and classify(above, T, tris, exact=exact).all()
    if exact:
        check_against_closed_form(pts, got, lambda p: rect_occluded(p, target, occ, 1.0))
    else:
        # sampling only: every occlusion it reports is real
        truth = np.array([rect_occluded(p, target, occ, 1.0)[0] for p in pts])
        assert not (~got & ~truth).any()


def test_large_occluder_shadow_column_and_gap_below():
    target = (0, 0, 1, 1)
    occ = (-1, -1, 2, 2)
    T = rect(*target)
    tris = quad_tris(rect(*occ, z=1.0))
    rng = np.random.default_rng(2)
    pts = random_points(rng, 1500, [-3, -3, 0.01], [4, 4, 3])
    got = classify(pts, T, tris)
    check_against_closed_form(pts, got, lambda p: rect_occluded(p, target, occ, 1.0))
    # right above the target: below the occluder visible, above it occluded
    col = np.array([[0.5, 0.5, z] for z in (0.2, 0.5, 0.9, 1.1, 2.0, 10.0)])
    assert classify(col, T, tris).tolist() == [True, True, True, False, False, False]


def test_hole_gives_viewing_cone():
    target = (0, 0, 1, 1)
    hole = (0.25, 0.25, 0.75, 0.75)
    T = rect(*target)
    tris = frame_tris((-10, -10, 11, 11), hole, 1.0)
    # the cone: apex at (0.5, 0.5, 2): a 0.5-wide hole at height 1 over a 1-wide target
    apex = classify(np.array([[0.5, 0.5, 1.9], [0.5, 0.5, 2.1], [0.5, 0.5, 1.5]]), T, tris)
    assert apex.tolist() == [True, False, True]
    rng = np.random.default_rng(3)
    pts = np.concatenate(
        [random_points(rng, 1000, [-0.5, -0.5, 1.0], [1.5, 1.5, 2.2]),
         random_points(rng, 300, [-3, -3, 0.01], [4, 4, 4])]
    )
    got = classify(pts, T, tris)
    check_against_closed_form(
        pts, got, lambda p: rect_occluded(p, target, (-10, -10, 11, 11), 1.0, occ_hole=hole)
    )


def test_target_with_hole_and_occluder_over_the_hole():
    target, thole = (0, 0, 2, 2), (0.5, 0.5, 1.5, 1.5)
    occ = (0.8, 0.8, 1.2, 1.2)
    T = rect(*target)
    H = rect(*thole)[::-1]
    tris = quad_tris(rect(*occ, z=0.5))
    pts = np.array([[1.0, 1.0, 3.0], [3.0, 1.0, 3.0]])
    assert classify(pts, T, tris, holes=[H]).tolist() == [True, False]
    rng = np.random.default_rng(4)
    pts = random_points(rng, 1500, [-2, -2, 0.01], [4, 4, 4])
    got = classify(pts, T, tris, holes=[H])
    check_against_closed_form(
        pts, got, lambda p: rect_occluded(p, target, occ, 0.5, target_hole=thole)
    )
    # without the hole in the target, the same occluder blocks from everywhere above it
    assert not classify(np.array([[1.0, 1.0, 3.0]]), T, tris)[0]


def test_nonconvex_target_occluder_over_the_notch():
    L = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [1, 2, 0], [0, 2, 0]], float)
    tris = quad_tris(rect(1.2, 1.2, 1.8, 1.8, z=0.5))
    pts = np.array([[1.5, 1.5, 3.0], [1.5, 1.5, 0.6], [3.0, 0.5, 3.0], [-1.0, -1.0, 3.0]])
    # Section of the pyramid at z = 0.5: the L scaled by lam = 1 - 0.5 / z_p about p.
    # (1.5, 1.5, 3): notch -> [1.083, 1.917]^2 contains the occluder -> visible;
    # (1.5, 1.5, 0.6): lam = 1/6, the section lies inside the occluder -> occluded;
    # (3, 0.5, 3): notch -> [1.333, 2.167] x [0.917, 1.75]; the occluder's strip
    #   x in [1.2, 1.333] lies over material -> occluded;
    # (-1, -1, 3): square -> [-1/6, 1.5]^2, notch -> [0.667, 1.5]^2 contains the part
    #   [1.2, 1.5]^2 of the occluder inside the square -> visible.
    assert classify(pts, L, tris).tolist() == [True, False, False, True]
    # the convex hull target (the full square) is occluded from the first point
    assert not classify(pts[:1], rect(0, 0, 2, 2), tris)[0]


def test_pocket_walls_touching_target_boundary():
    """Target at the bottom of a square pocket: seen only from the column above it."""
    T = rect(0, 0, 1, 1)
    walls = []
    for a, b in [((0, 0), (1, 0)), ((1, 0), (1, 1)), ((1, 1), (0, 1)), ((0, 1), (0, 0))]:
        walls.append(np.array([[*a, -0.5], [*b, -0.5], [*b, 1.0], [*a, 1.0]], float))
    tris = np.concatenate([quad_tris(w) for w in walls])
    # the target's own face and a coplanar floor around the pocket: must be ignored
    tris = np.concatenate([tris, quad_tris(T), frame_tris((-3, -3, 4, 4), (0, 0, 1, 1), 0.0)])
    rng = np.random.default_rng(5)
    pts = random_points(rng, 2000, [-2, -2, 0.001], [3, 3, 3])
    got = classify(pts, T, tris)
    m = 1e-6
    in_col = (pts[:, 0] > m) & (pts[:, 0] < 1 - m) & (pts[:, 1] > m) & (pts[:, 1] < 1 - m)
    out_col = (pts[:, 0] < -m) | (pts[:, 0] > 1 + m) | (pts[:, 1] < -m) | (pts[:, 1] > 1 + m)
    assert in_col.sum() > 50 and out_col.sum() > 50
    assert got[in_col].all(), pts[in_col & ~got][:5]
    assert not got[out_col].any(), pts[out_col & got][:5]
    # points inside the pocket, close to the walls and the target
    near = np.array([[0.001, 0.5, 0.001], [0.999, 0.999, 0.5], [0.5, 0.5, 1e-5]])
    assert classify(near, T, tris).all()


def test_viewpoints_behind_or_on_target_plane_never_see():
    T = rect(0, 0, 1, 1)
    pts = np.array([[0.5, 0.5, -1.0], [0.5, 0.5, 0.0], [3.0, 3.0, -0.1], [0.5, 0.5, 1.0]])
    got = classify(pts, T, np.zeros((0, 3, 3)))
    assert got.tolist() == [False, False, False, True]


def test_occluder_straddling_target_plane():
    """A vertical plate crossing z = 0 beside the target: its half below cannot block."""
    T = rect(0, 0, 1, 1)
    plate = np.array([[2, -5, -1], [2, 5, -1], [2, 5, 1], [2, -5, 1]], float)  # x = 2
    tris = quad_tris(plate)
    rng = np.random.default_rng(6)
    pts = random_points(rng, 1500, [-3, -3, 0.01], [5, 3, 3])
    got = classify(pts, T, tris)
    # closed form: p beyond the plate (x > 2) sees T iff the lowest sight line, the one to
    # the near target edge (x = 1), passes above the plate's top edge at x = 2:
    # z_p * (2 - 1) / (x_p - 1) > 1
    x, z = pts[:, 0], pts[:, 2]
    with np.errstate(divide="ignore"):
        zc = z / (x - 1.0)  # height at x = 2 of the line from (1, z=0) to p
    truth = np.where(x < 2, True, zc > 1.0)
    amb = (np.abs(x - 2) < 1e-6) | ((x > 2) & (np.abs(zc - 1.0) < 1e-6))
    assert not ((truth != got) & ~amb).any()
    assert truth.sum() > 50 and (~truth).sum() > 50


def test_several_occluders_and_tilted_frame():
    """Two occluders, and the whole scene rotated: the result is frame-independent."""
    target, o1, o2 = (0, 0, 1, 1), (1.5, 0, 2.5, 1), (-1.5, -1.5, -0.5, 2.5)
    T = rect(*target)
    tris = np.concatenate([quad_tris(rect(*o1, z=1.0)), quad_tris(rect(*o2, z=0.7))])
    rng = np.random.default_rng(7)
    pts = random_points(rng, 1500, [-3, -3, 0.01], [4, 4, 3])
    def combined(p):
        a, aa = rect_occluded(p, target, o1, 1.0)
        b, bb = rect_occluded(p, target, o2, 0.7)
        return a or b, (aa and not b) or (bb and not a) or (aa and bb)

    got = classify(pts, T, tris)
    check_against_closed_form(pts, got, combined)
    rot = trimesh.transformations.random_rotation_matrix(np.random.default_rng(8).random(3))
    R, t = rot[:3, :3], np.array([5.0, -2.0, 1.0])
    Tr = T @ R.T + t
    tr = tris @ R.T + t
    s = oracle.target_samples(Tr, density=12)
    got_r = oracle.sees_whole_target(pts @ R.T + t, s, tr, R @ Z, Tr[0], target_loops=[Tr])
    amb = np.array([combined(p)[1] for p in pts])
    assert ((got_r == got) | amb).all()


def test_exact_step_catches_occluder_between_samples():
    """A small occluder just above the target falls between the grid samples."""
    T = rect(0, 0, 1, 1)
    c, r, h = 0.5, 0.01, 0.01  # grid samples at 0.0625 + k * 0.125: none within 0.06 of c
    tris = quad_tris(rect(c - r, c - r, c + r, c + r, z=h))
    pts = np.array([[0.5, 0.5, 2.0], [0.3, 0.6, 1.0], [-1.0, 0.5, 0.5]])
    sampled = classify(pts, T, tris, density=8, exact=False)
    exact = classify(pts, T, tris, density=8, exact=True)
    assert sampled.all(), "scene no longer exercises the exact step"
    assert not exact.any(), "the occluder lies inside every viewing pyramid"


def test_culling_does_not_change_sampled_answer():
    """Brute force (every triangle, every sample) equals the culled sampled answer."""
    rng = np.random.default_rng(9)
    T = rect(0, 0, 1, 1)
    s = oracle.target_samples(T, density=6)
    centres = rng.uniform([-3, -3, -0.3], [4, 4, 2], size=(20, 1, 3))
    tris = centres + rng.normal(scale=0.3, size=(20, 3, 3))
    pts = random_points(rng, 400, [-3, -3, 0.01], [4, 4, 3])
    got = oracle.sees_whole_target(pts, s, tris, Z, O3)
    brute = np.array([not oracle.segments_hit_triangles(p, s, tris, 1e-9).any() for p in pts])
    assert (got == brute).all()
    assert got.sum() > 20 and (~got).sum() > 20
    # the exact answer only adds occlusions
    ex = oracle.sees_whole_target(pts, s, tris, Z, O3, target_loops=[T])
    assert not (ex & ~got).any()


def test_exact_step_matches_dense_sampling_on_random_soup():
    """Exact witnesses agree with very dense sampling except where sampling misses."""
    rng = np.random.default_rng(10)
    T = np.array([[0, 0, 0], [1, 0, 0], [1.2, 0.8, 0], [0.4, 0.5, 0], [0, 1, 0]], float)
    centres = rng.uniform([-1, -1, 0.1], [2, 2, 1.5], size=(25, 1, 3))
    tris = centres + rng.normal(scale=0.25, size=(25, 3, 3))
    pts = random_points(rng, 300, [-2, -2, 0.05], [3, 3, 3])
    ex = classify(pts, T, tris, density=8, exact=True)
    dense = classify(pts, T, tris, density=120, exact=False)
    assert not (ex & ~dense).any(), "exact says visible where a dense sample is blocked"
    assert (ex != dense).sum() <= 0.03 * len(pts)


# ---------------------------------------------------------------------------------------
# winding number
# ---------------------------------------------------------------------------------------


def test_winding_number_box_and_annulus():
    rng = np.random.default_rng(11)
    box = trimesh.creation.box(extents=[1, 2, 3])
    pts = rng.uniform(-2, 2, size=(2000, 3))
    w = oracle.winding_number(box.vertices, box.faces, pts)
    truth = np.all(np.abs(pts) < [0.5, 1, 1.5], axis=1)
    assert ((w > 0.5) == truth).all()
    assert np.allclose(w[truth], 1, atol=1e-9) and np.allclose(w[~truth], 0, atol=1e-9)

    ann = trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=1.0, sections=256)
    pts = rng.uniform(-1.2, 1.2, size=(2000, 3))
    r = np.hypot(pts[:, 0], pts[:, 1])
    truth = (r > 0.5) & (r < 1.0) & (np.abs(pts[:, 2]) < 0.5)
    # the 256-gon approximates the circles within 1 - cos(pi/256) < 1e-4
    amb = (np.abs(r - 0.5) < 1e-4) | (np.abs(r - 1.0) < 1e-4)
    assert ((oracle.inside_mesh(ann, pts) == truth) | amb).all()


def test_winding_number_ignores_sliver_shell():
    """A zero-volume shell (a flat doubled triangle) does not change the answer."""
    box = trimesh.creation.box(extents=[1, 1, 1])
    V = np.concatenate([box.vertices, [[2, 0, 0], [3, 0, 0], [2, 1, 0]]])
    k = len(box.vertices)
    F = np.concatenate([box.faces, [[k, k + 1, k + 2], [k, k + 2, k + 1]]])
    pts = np.array([[0, 0, 0], [2.3, 0.3, 1e-6], [2.3, 0.3, -1e-6], [5, 5, 5]], float)
    assert (oracle.winding_number(V, F, pts) > 0.5).tolist() == [True, False, False, False]


# ---------------------------------------------------------------------------------------
# speed
# ---------------------------------------------------------------------------------------


def test_speed_on_largest_real_part(mesh_dir):
    """2,000 viewpoints x ~400 samples on a 7.4k-triangle part: well under a minute."""
    mesh = trimesh.load(mesh_dir / "ADIS16480.STL", force="mesh")
    tris = mesh.vertices[mesh.faces]
    lo, hi = mesh.bounds
    c, ext = (lo + hi) / 2, hi - lo
    # a target plane through the middle of the part: many triangles in front of it
    s = 0.2 * ext
    T = np.array([[c[0] - s[0], c[1] - s[1], c[2]], [c[0] + s[0], c[1] - s[1], c[2]],
                  [c[0] + s[0], c[1] + s[1], c[2]], [c[0] - s[0], c[1] + s[1], c[2]]])
    samples = oracle.target_samples(T, density=32)
    assert 300 <= len(samples) <= 600
    rng = np.random.default_rng(12)
    pts = rng.uniform(lo - ext, hi + ext, size=(2000, 3))
    pts[:, 2] = rng.uniform(c[2], hi[2] + ext[2], 2000)
    t0 = time.perf_counter()
    got = oracle.sees_whole_target(pts, samples, tris, Z, T[0], target_loops=[T])
    dt = time.perf_counter() - t0
    print(f"oracle: {len(pts)} viewpoints x {len(samples)} samples x {len(tris)} tris: {dt:.1f}s")
    assert got.dtype == bool and got.shape == (2000,)
    assert dt < 45.0
