"""Ray-cast renderer: pixel areas, seen fraction against analytic polygon clipping, PNG,
texture (chessboard) and noise."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh
from shapely.geometry import Polygon

from planner.camera import Camera, look_at
from planner.render import (
    BACKGROUND,
    TARGET,
    Scene,
    SceneObject,
    TargetPolygon,
    checkerboard_object,
    encode_png,
    measure_seen,
    render,
    render_layers,
    render_png,
    seen_fraction,
)

SQUARE = np.array([[-20.0, -20.0, 0.0], [20.0, -20.0, 0.0], [20.0, 20.0, 0.0], [-20.0, 20.0, 0.0]])


def _rect(x0: float, x1: float, y0: float, y1: float, z: float) -> trimesh.Trimesh:
    """A zero-thickness rectangle in the plane z (two triangles)."""
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


def _image_area(cam: Camera, camera2object: np.ndarray, poly: Polygon) -> float:
    """Exact image area (px^2) of a polygon in the z = 0 plane under an ideal pinhole."""
    total = 0.0
    geoms = getattr(poly, "geoms", [poly])
    for g in geoms:
        for ring, sign in [(g.exterior, 1.0)] + [(r, -1.0) for r in g.interiors]:
            xy = np.asarray(ring.coords)[:-1]
            uv = cam.project_from(camera2object, np.column_stack([xy, np.zeros(len(xy))]))
            x, y = uv[:, 0], uv[:, 1]
            total += sign * abs(0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return total


def _shadow(eye: np.ndarray, rect_xy: np.ndarray, h: float) -> Polygon:
    """Central projection from eye of a polygon at height h onto the plane z = 0."""
    P = np.column_stack([rect_xy, np.full(len(rect_xy), h)])
    s = eye[2] / (eye[2] - h)
    Q = eye + (P - eye) * s
    return Polygon(Q[:, :2])


def test_head_on_square_has_the_expected_pixel_count():
    # square pixels, f = 1000 px; a 100 mm square at 1000 mm spans exactly 100 x 100 pixels,
    # its edges on pixel boundaries (u = 189.5 .. 289.5, v = 141.5 .. 241.5)
    cam = Camera.from_matrix(480, 384, [[1000.0, 0, 239.5], [0, 1000.0, 191.5], [0, 0, 1]])
    sq = SQUARE * 2.5
    T = look_at(np.array([0.0, 0.0, 1000.0]), np.zeros(3), up_hint=np.array([0.0, -1.0, 0.0]))
    scene = Scene([], target=TargetPolygon(sq))
    for s in (1, 4):
        lay = render_layers(cam, T, scene, supersample=s)
        assert lay.target_area_px() == 10000.0
        ys, xs = np.nonzero(lay.label[::s, ::s] == TARGET)
        assert (xs.min(), xs.max(), ys.min(), ys.max()) == (190, 289, 142, 241)
    img = render(cam, T, scene, supersample=1, edges=False)
    assert np.count_nonzero(np.any(img != img[0, 0], axis=2)) == 10000


def test_oblique_square_area_matches_projection():
    cam = Camera.javelin()
    T = look_at(np.array([130.0, -170.0, 420.0]), np.array([3.0, -2.0, 0.0]), roll=0.3)
    expect = _image_area(cam, T, Polygon(SQUARE[:, :2]))
    m = measure_seen(cam, T, None, SQUARE)
    assert m.fraction == 1.0
    assert m.target_area_px == pytest.approx(expect, rel=1e-3)
    lay = render_layers(cam, T, Scene([], target=TargetPolygon(SQUARE)), supersample=4)
    perimeter = Polygon(cam.project_from(T, SQUARE)).length
    assert abs(lay.target_area_px() - expect) <= perimeter / 4  # one sample row per edge


def test_seen_fraction_unoccluded_is_one_even_with_the_target_on_the_occluder():
    cam = Camera.javelin()
    box = trimesh.creation.box(extents=[40.0, 40.0, 10.0])
    box.apply_translation([0.0, 0.0, -5.0])  # its top face is the target square
    for eye in ([0.0, 0.0, 300.0], [150.0, 90.0, 200.0], [-250.0, 10.0, 60.0]):
        T = look_at(np.array(eye), np.zeros(3), roll=0.2)
        assert seen_fraction(cam, T, box, SQUARE) == 1.0
        assert seen_fraction(cam, T, None, SQUARE) == 1.0


def test_seen_fraction_half_covered_head_on():
    cam = Camera.javelin()
    T = look_at(np.array([0.0, 0.0, 400.0]), np.zeros(3))
    occ = _rect(-100.0, 0.0, -100.0, 100.0, 200.0)  # its edge x = 0 shadows exactly half
    f = seen_fraction(cam, T, occ, SQUARE)
    assert abs(f - 0.5) < 1e-3
    assert f < 1.0


@pytest.mark.parametrize(
    "eye, x_s, h, angle",
    [
        ([60.0, -90.0, 300.0], 4.0, 120.0, 0.0),
        ([-140.0, 60.0, 250.0], -7.5, 60.0, 0.7),
        ([20.0, 200.0, 180.0], 12.0, 30.0, -1.1),
    ],
)
def test_seen_fraction_oblique_matches_analytic(eye, x_s, h, angle):
    cam = Camera.javelin()
    eye = np.array(eye)
    T = look_at(eye, np.array([1.0, 2.0, 0.0]), roll=0.5)
    # the occluder's shadow on z = 0 is the half-plane left of a line through (x_s, 0)
    # with direction `angle`; build the occluder at height h by projecting it back to the eye
    d = np.array([np.cos(angle), np.sin(angle)])
    nrm = np.array([-d[1], d[0]])
    c = np.array([x_s, 0.0])
    shadow_xy = np.array([c - 80 * d, c + 80 * d, c + 80 * d + 80 * nrm, c - 80 * d + 80 * nrm])
    Q = np.column_stack([shadow_xy, np.zeros(4)])
    P = eye + (Q - eye) * ((eye[2] - h) / eye[2])
    assert np.allclose(P[:, 2], h)
    occ = trimesh.Trimesh(P, [[0, 1, 2], [0, 2, 3]], process=False)
    tgt = Polygon(SQUARE[:, :2])
    visible = tgt.difference(Polygon(shadow_xy))
    expect = _image_area(cam, T, visible) / _image_area(cam, T, tgt)
    assert 0.05 < expect < 0.95
    got = seen_fraction(cam, T, occ, SQUARE)
    assert abs(got - expect) < 1e-3


def test_seen_fraction_with_holes_and_back_side():
    cam = Camera.javelin()
    hole = np.array([[-5.0, -5.0, 0.0], [-5.0, 5.0, 0.0], [5.0, 5.0, 0.0], [5.0, -5.0, 0.0]])
    T = look_at(np.array([0.0, 0.0, 400.0]), np.zeros(3))
    # an occluder covering exactly the hole's shadow hides nothing of the target
    occ = _rect(-2.5, 2.5, -2.5, 2.5, 200.0)
    m = measure_seen(cam, T, occ, SQUARE, holes=[hole])
    assert m.fraction == pytest.approx(1.0, abs=1e-3)
    assert m.target_area_px == pytest.approx((40 * 40 - 10 * 10) * 1200 * 1280 / 400.0**2, rel=1e-3)
    # seen from behind the target's plane: nothing of its front is visible
    Tb = look_at(np.array([0.0, 0.0, -400.0]), np.zeros(3))
    assert seen_fraction(cam, Tb, None, SQUARE) == 0.0


def test_render_colours_labels_and_png():
    cam = Camera.javelin()
    box = trimesh.creation.box(extents=[60.0, 60.0, 20.0])
    box.apply_translation([0.0, 0.0, -10.0])
    occ = _rect(-100.0, 0.0, -100.0, 100.0, 150.0)
    scene = Scene([SceneObject(box, color=(100, 200, 100)), SceneObject(occ, color=(90, 90, 220))],
                  target=TargetPolygon(SQUARE, color=(240, 40, 40)))
    T = look_at(np.array([0.0, 0.0, 400.0]), np.zeros(3), up_hint=np.array([0.0, 1.0, 0.0]))
    lay = render_layers(cam, T, scene)
    img = render(cam, T, scene, supersample=2, edges=False, depth_cue=0.0)
    assert img.shape == (384, 480, 3) and img.dtype == np.uint8
    # the target's uncovered half is red, the occluder blue, the box top green, corners empty
    uv = cam.project_from(T, np.array([[10.0, 0.0, 0.0], [-10.0, 0.0, 0.0], [25.0, 0.0, 0.0]]))
    (u1, v1), (u2, v2), (u3, v3) = np.rint(uv).astype(int)
    assert lay.label[v1, u1] == TARGET and lay.label[v2, u2] == 1 and lay.label[v3, u3] == 0
    assert lay.label[0, 479] == BACKGROUND
    r, g, b = img[v1, u1].astype(int)
    assert r > 200 and g < 60 and b < 60
    r, g, b = img[v2, u2].astype(int)
    assert b > 200 and r < 100
    assert lay.depth[v1, u1] == pytest.approx(400.0, rel=1e-9)
    png = render_png(cam, T, scene, supersample=2, edges=False, depth_cue=0.0)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, img)
    assert encode_png(img[:, :, 0])[:4] == b"\x89PNG"


def test_defocus_blurs_only_out_of_focus_views():
    cam = Camera.javelin()  # in focus from 221.6 mm to 286.7 mm
    scene, _ = _board_scene()
    target = np.array([48.0, 30.0, 0.0])

    def sharpness(dist: float) -> float:
        T = look_at(target + [0.0, 0.0, dist], target, up_hint=np.array([0.0, 1.0, 0.0]))
        g = cv2.cvtColor(render(cam, T, scene, supersample=2, defocus_unit_mm=1.0), cv2.COLOR_RGB2GRAY)
        g0 = cv2.cvtColor(render(cam, T, scene, supersample=2), cv2.COLOR_RGB2GRAY)
        return float(cv2.Laplacian(g.astype(np.float64), cv2.CV_64F).var() / cv2.Laplacian(g0.astype(np.float64), cv2.CV_64F).var())

    assert sharpness(250.0) > 0.9  # at the focus distance: essentially unchanged
    assert sharpness(150.0) < 0.3  # far inside the near limit: visibly blurred


def test_lambertian_headlight_shading():
    cam = Camera.javelin()
    plane = _rect(-200.0, 200.0, -200.0, 200.0, 0.0)
    scene = Scene([SceneObject(plane, color=(200, 200, 200))])
    kw = dict(ambient=0.0, edges=False, depth_cue=0.0)
    bright = render(cam, look_at(np.array([0.0, 0.0, 400.0]), np.zeros(3)), scene, **kw)
    ang = np.deg2rad(60.0)
    oblique = render(cam, look_at(np.array([0.0, -400 * np.sin(ang), 400 * np.cos(ang)]), np.zeros(3)), scene, **kw)
    c = (192, 240)
    assert bright[c][0] == 200
    assert abs(int(oblique[c][0]) - 200 * np.cos(ang)) <= 1


def test_depth_cue_and_outlines_help_reading_the_scene():
    cam = Camera.javelin()
    # a plate with a square hole, 40 mm above a floor: seen from above through the hole
    plate = trimesh.util.concatenate([_rect(-200, -20, -200, 200, 40.0), _rect(20, 200, -200, 200, 40.0),
                                      _rect(-20, 20, -200, -20, 40.0), _rect(-20, 20, 20, 200, 40.0)])
    floor = _rect(-200.0, 200.0, -200.0, 200.0, 0.0)
    scene = Scene([SceneObject(plate, color=(180, 180, 180)), SceneObject(floor, color=(180, 180, 180))])
    T = look_at(np.array([0.0, 0.0, 300.0]), np.zeros(3), up_hint=np.array([0.0, 1.0, 0.0]))
    flat = render(cam, T, scene, edges=False, depth_cue=0.0).astype(int)
    cued = render(cam, T, scene).astype(int)
    inside, outside = (192, 240), (192, 400)  # floor through the hole / plate
    assert abs(flat[inside][0] - flat[outside][0]) <= 1  # same colour, same normal: indistinguishable
    assert cued[inside][0] < cued[outside][0] - 20  # the farther floor is darker
    u_edge = int(round(cam.project_from(T, np.array([[20.0, 0.0, 40.0]]))[0, 0]))
    assert cued[192, u_edge][0] < 0.7 * cued[outside][0]  # the hole's rim is outlined


def _board_scene(square: float = 12.0, pattern=(9, 6)):
    board2object = np.eye(4)
    return Scene([checkerboard_object(board2object, pattern, square)]), board2object


def _corner_errors(img, cam, T, pattern, square):
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    ok, corners = cv2.findChessboardCorners(gray, pattern)
    assert ok
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)).reshape(-1, 2)
    i, j = np.meshgrid(np.arange(pattern[0]), np.arange(pattern[1]))
    obj = np.column_stack([i.ravel() * square, j.ravel() * square, np.zeros(i.size)])
    truth = cam.project_from(T, obj)
    # OpenCV's ordering depends on the view: match each corner to its nearest projection
    dist = np.linalg.norm(corners[:, None, :] - truth[None, :, :], axis=2)
    nearest = dist.argmin(axis=1)
    assert len(set(nearest.tolist())) == len(truth)
    return dist[np.arange(len(corners)), nearest]


def test_checkerboard_texture_is_exact_at_pixel_centres():
    cam = Camera.javelin()
    scene, _ = _board_scene()
    T = look_at(np.array([90.0, -120.0, 380.0]), np.array([48.0, 30.0, 0.0]), roll=0.25)
    lay = render_layers(cam, T, scene, supersample=1)
    # independent: intersect each pixel ray with z = 0 and colour by square parity
    rays = cam.pixel_rays() @ T[:3, :3].T
    t = -T[2, 3] / rays[:, 2]
    p = T[:3, 3] + t[:, None] * rays
    fx, fy = p[:, 0] / 12.0, p[:, 1] / 12.0
    on_board = (fx > -1) & (fx < 9) & (fy > -1) & (fy < 6)
    dark = ((np.floor(fx) + np.floor(fy)) % 2 == 0) & on_board
    clear = (np.abs(fx - np.rint(fx)) > 1e-6) & (np.abs(fy - np.rint(fy)) > 1e-6)
    got = lay.rgb.reshape(-1, 3)[:, 0]
    assert dark.sum() > 10000
    assert np.all(got[dark & clear] == 20) and np.all(got[~dark & clear & on_board] == 235)


def test_checkerboard_corners_detected_where_projected():
    cam = Camera.javelin()
    scene, _ = _board_scene()
    T = look_at(np.array([90.0, -120.0, 380.0]), np.array([48.0, 30.0, 0.0]), roll=0.25)
    img = render(cam, T, scene, supersample=4, psf_sigma_px=0.8)
    err = _corner_errors(img, cam, T, (9, 6), 12.0)
    # cornerSubPix alone is biased by up to ~0.08 px on ideal synthetic corners
    assert np.sqrt(np.mean(err**2)) < 0.12


def test_pixel_noise_and_warp_noise():
    cam = Camera.javelin()
    scene, _ = _board_scene()
    T = look_at(np.array([40.0, -60.0, 400.0]), np.array([48.0, 30.0, 0.0]), roll=0.1)
    clean = render(cam, T, scene, supersample=2)
    noisy = render(cam, T, scene, supersample=2, noise_sigma=6.0, rng=1)
    mid = (clean > 30) & (clean < 225)  # away from clipping
    d = noisy.astype(float) - clean.astype(float)
    assert np.std(d[mid]) == pytest.approx(6.0, rel=0.05)
    assert abs(np.mean(d[mid])) < 0.1
    warped = render(cam, T, scene, supersample=4, psf_sigma_px=0.8, warp_px=0.3, rng=7)
    err = _corner_errors(warped, cam, T, (9, 6), 12.0)
    rms = np.sqrt(np.mean(err**2))
    assert 0.22 < rms < 0.42  # 0.3 px warp combined with the detector's ~0.1 px
    a = render(cam, T, scene, supersample=1, warp_px=0.3, noise_sigma=2.0, rng=7)
    assert np.array_equal(a, render(cam, T, scene, supersample=1, warp_px=0.3, noise_sigma=2.0, rng=7))
    assert not np.array_equal(a, render(cam, T, scene, supersample=1, warp_px=0.3, noise_sigma=2.0, rng=8))


def test_figure9_render_and_seen_fraction_agree():
    from planner.render import scene_for
    from planner.scenes import figure9

    part, target, _ = figure9()
    cam = Camera.javelin()
    scene = scene_for(part.mesh, target.polygon, target.holes)
    alone = Scene([], target=TargetPolygon(target.polygon, target.holes))
    for eye, whole in (([55.0, 35.0, 220.0], True), ([25.0, 72.0, 200.0], False)):
        T = look_at(np.array(eye), target.centroid)
        m = measure_seen(cam, T, part.mesh, target.polygon, target.holes)
        seen = render_layers(cam, T, scene, supersample=3).target_area_px()
        full = render_layers(cam, T, alone, supersample=3).target_area_px()
        assert full == pytest.approx(m.target_area_px, rel=2e-3)
        assert seen / full == pytest.approx(m.fraction, abs=5e-3)
        assert (m.fraction == 1.0) == whole


def test_numpy_fallback_intersector_agrees(monkeypatch):
    from trimesh.ray.ray_triangle import RayMeshIntersector

    import planner.render as R

    cam = Camera.javelin()
    eye = np.array([60.0, -90.0, 300.0])
    T = look_at(eye, np.array([1.0, 2.0, 0.0]), roll=0.5)
    occ = _rect(-300.0, 4.0, -300.0, 300.0, 120.0)
    box = trimesh.creation.box(extents=[40.0, 40.0, 10.0])
    box.apply_translation([0.0, 0.0, -5.0])
    fast = measure_seen(cam, T, [occ, box], SQUARE, min_samples=20_000)
    assert Scene([occ]).uses_embree
    monkeypatch.setattr(R, "_make_intersector", lambda mesh: RayMeshIntersector(mesh))
    assert not Scene([occ]).uses_embree
    slow = measure_seen(cam, T, [occ, box], SQUARE, min_samples=20_000)
    assert slow.target_samples == fast.target_samples
    assert abs(slow.seen_samples - fast.seen_samples) <= 2
