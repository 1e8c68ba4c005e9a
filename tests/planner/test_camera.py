"""Camera model: projection against OpenCV, back-projection, field of view, depth of field,
look_at poses."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from planner.camera import Camera, CameraError, look_at, optical_axis_error

DISTORTIONS = [
    (),
    (-0.21, 0.06, 0.0012, -0.0021, 0.011),
    (-0.2, 0.05, 0.001, -0.002, 0.01, 0.01, 0.002, 0.001),
    (-0.2, 0.05, 0.001, -0.002, 0.01, 0.01, 0.002, 0.001, 0.001, -0.001, 0.002, 0.0005),
]


def _points(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    return rng.uniform([-120, -90, 300], [120, 90, 900], (n, 3))


@pytest.mark.parametrize("dist", DISTORTIONS)
def test_project_agrees_with_opencv(dist):
    cam = Camera.javelin(dist_coeffs=dist)
    P = _points(np.random.default_rng(1))
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), cam.camera_matrix,
                               np.asarray(dist, dtype=np.float64) if dist else None)
    assert np.abs(ref.reshape(-1, 2) - cam.project(P)).max() < 1e-9


@pytest.mark.parametrize("dist", DISTORTIONS[:2])
def test_project_from_pose_agrees_with_opencv(dist):
    cam = Camera.javelin(dist_coeffs=dist)
    rng = np.random.default_rng(2)
    camera2object = look_at(np.array([150.0, -260.0, 420.0]), np.array([5.0, 8.0, 0.0]), roll=0.4)
    P = rng.uniform([-60, -60, -20], [60, 60, 20], (100, 3))
    object2camera = np.linalg.inv(camera2object)
    rvec, _ = cv2.Rodrigues(object2camera[:3, :3])
    ref, _ = cv2.projectPoints(P, rvec, object2camera[:3, 3], cam.camera_matrix,
                               np.asarray(dist, dtype=np.float64) if dist else None)
    assert np.abs(ref.reshape(-1, 2) - cam.project_from(camera2object, P)).max() < 1e-9


def test_points_behind_camera_are_nan():
    cam = Camera.javelin()
    uv = cam.project(np.array([[0.0, 0.0, -1.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]))
    assert np.all(np.isnan(uv[:2])) and np.allclose(uv[2], [cam.cx, cam.cy])


@pytest.mark.parametrize("dist", DISTORTIONS)
def test_pixel_rays_back_project(dist):
    cam = Camera.javelin(dist_coeffs=dist)
    rng = np.random.default_rng(3)
    px = rng.uniform([-0.5, -0.5], [cam.width - 0.5, cam.height - 0.5], (300, 2))
    rays = cam.pixel_rays(px)
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-14)
    assert np.all(rays[:, 2] > 0)
    assert np.abs(cam.project(rays * 700.0) - px).max() < 1e-9
    grid = cam.pixel_rays()
    assert grid.shape == (cam.width * cam.height, 3)
    # row-major: second ray is pixel (u=1, v=0)
    assert np.abs(cam.project(grid[1:2] * 3.0) - [[1.0, 0.0]]).max() < 1e-9


def test_field_of_view_ideal_and_off_centre():
    cam = Camera.javelin()
    assert cam.fov_horizontal == pytest.approx(2 * math.atan(240.0 / 1200.0), abs=1e-15)
    assert cam.fov_vertical == pytest.approx(2 * math.atan(192.0 / 1280.0), abs=1e-15)
    off = Camera.from_matrix(640, 480, [[800.0, 0, 300.0], [0, 820.0, 200.0], [0, 0, 1]])
    assert off.fov_horizontal == pytest.approx(math.atan(300.5 / 800.0) + math.atan(339.5 / 800.0), abs=1e-15)
    assert off.fov_vertical == pytest.approx(math.atan(200.5 / 820.0) + math.atan(279.5 / 820.0), abs=1e-15)


def test_field_of_view_with_barrel_distortion():
    k1 = -0.3
    cam = Camera.javelin(dist_coeffs=(k1, 0.0, 0.0, 0.0))
    # independent: solve fx * x (1 + k1 x^2) = 240 for the edge's normalized x by bisection
    lo, hi = 0.0, 0.5
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if 1200.0 * mid * (1 + k1 * mid * mid) < 240.0:
            lo = mid
        else:
            hi = mid
    assert cam.fov_horizontal == pytest.approx(2 * math.atan(lo), abs=1e-12)
    assert cam.fov_horizontal > Camera.javelin().fov_horizontal


def _blur_diameter_mm(cam: Camera, d: float) -> float:
    """Blur-circle diameter on the sensor of a point at distance d, lens focused at s
    (thin lens, from the image distances, independent of the DoF formulas)."""
    f, N, s = cam.focal_length_mm, cam.f_number, cam.focus_distance_mm
    v_s = 1.0 / (1.0 / f - 1.0 / s)
    v_d = 1.0 / (1.0 / f - 1.0 / d)
    return (f / N) * abs(v_d - v_s) / v_d


def test_depth_of_field_limits_have_the_permissible_blur():
    cam = Camera.javelin()
    near, far = cam.depth_of_field()
    assert near < cam.focus_distance_mm < far
    assert _blur_diameter_mm(cam, near) == pytest.approx(cam.coc_mm, rel=1e-9)
    assert _blur_diameter_mm(cam, far) == pytest.approx(cam.coc_mm, rel=1e-9)
    assert _blur_diameter_mm(cam, 0.99 * near) > cam.coc_mm
    assert _blur_diameter_mm(cam, 1.01 * far) > cam.coc_mm
    assert cam.in_focus(np.array([near * 1.001, far * 0.999, near * 0.99, far * 1.01])).tolist() == [True, True, False, False]
    assert cam.in_focus(np.array([0.25]), unit_mm=1000.0).tolist() == [True]
    # values for the documented default lens
    assert (near, far) == pytest.approx((221.637, 286.687), abs=1e-3)


def test_depth_of_field_beyond_hyperfocal_is_infinite():
    cam = Camera.javelin()
    H = cam.hyperfocal_distance_mm
    near, far = cam.depth_of_field(H * 1.5)
    assert far == math.inf
    assert _blur_diameter_mm(cam.with_lens(focus_distance_mm=H * 1.5), near) == pytest.approx(cam.coc_mm, rel=1e-9)
    assert cam.depth_of_field(H)[0] == pytest.approx(H / 2, rel=1e-2)


def _random_views(rng: np.random.Generator, n: int):
    for _ in range(n):
        scale = 10.0 ** rng.uniform(-2, 4)
        target = rng.uniform(-1, 1, 3) * scale
        eye = target + rng.normal(size=3) * scale * rng.uniform(0.1, 5)
        yield eye, target, rng.uniform(-math.pi, math.pi)


def test_look_at_axis_passes_through_target():
    rng = np.random.default_rng(4)
    worst = 0.0
    for eye, target, roll in _random_views(rng, 2000):
        T = look_at(eye, target, roll)
        R = T[:3, :3]
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        assert np.array_equal(T[:3, 3], eye) and np.array_equal(T[3], [0, 0, 0, 1])
        worst = max(worst, optical_axis_error(T, target))
    assert worst < 1e-9


def test_look_at_projects_target_to_principal_point():
    cam = Camera.javelin()
    T = look_at(np.array([300.0, 200.0, 500.0]), np.array([10.0, 20.0, 5.0]), roll=1.1)
    uv = cam.project_from(T, np.array([[10.0, 20.0, 5.0]]))
    assert np.abs(uv - [[cam.cx, cam.cy]]).max() < 1e-9


def test_look_at_up_hint_and_roll():
    eye, target = np.array([100.0, -200.0, 300.0]), np.array([0.0, 0.0, 0.0])
    T0 = look_at(eye, target, 0.0)
    x, y = T0[:3, 0], T0[:3, 1]
    assert abs(x[2]) < 1e-15  # image rows horizontal: x has no z component
    assert -y[2] > 0  # image "up" (-y) points up in the object
    for r in (0.3, -2.0, math.pi):
        c, s = math.cos(r), math.sin(r)
        Rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        assert np.abs(look_at(eye, target, r) - T0 @ Rz).max() < 1e-12
    # straight down: falls back to +y as up
    Td = look_at(np.array([0.0, 0.0, 100.0]), np.zeros(3))
    assert np.allclose(Td[:3, 2], [0, 0, -1]) and -Td[1, 1] > 0.99
    Tu = look_at(eye, target, 0.0, up_hint=np.array([1.0, 0.0, 0.0]))
    assert abs(Tu[:3, 0] @ [1.0, 0, 0]) < 1e-12 and -Tu[:3, 1] @ [1.0, 0, 0] > 0


def test_look_at_rejects_degenerate():
    with pytest.raises(CameraError):
        look_at(np.ones(3), np.ones(3))
    with pytest.raises(CameraError):
        look_at(np.zeros(3), np.array([0.0, 0.0, 1.0]), up_hint=np.array([0.0, 0.0, 2.0]))
    with pytest.raises(CameraError):
        look_at(np.zeros(3), np.array([1.0, 0.0, 0.0]), up_hint=np.zeros(3))


def test_dict_round_trip_and_matrix_constructor():
    cam = Camera.javelin(dist_coeffs=DISTORTIONS[1])
    back = Camera.from_dict(cam.to_dict())
    assert back == cam
    assert np.array_equal(back.camera_matrix, cam.camera_matrix)
    m = Camera.from_dict({"width": 640, "height": 480, "camera_matrix": [[800, 0, 319.5], [0, 800, 239.5], [0, 0, 1]],
                          "focal_length_mm": 8.0})
    assert m.pixel_size_mm.tolist() == [0.01, 0.01]
    s = Camera.from_dict({"width": 100, "height": 80, "focal_length_mm": 12.0, "pixel_size_mm": 0.01})
    assert (s.fx, s.fy, s.cx, s.cy) == (1200.0, 1200.0, 49.5, 39.5)


@pytest.mark.parametrize(
    "bad",
    [
        {"width": 0, "height": 10, "focal_length_mm": 8, "pixel_size_mm": 0.01},
        {"width": 10, "height": 10, "focal_length_mm": -8, "pixel_size_mm": 0.01},
        {"width": 10, "height": 10, "camera_matrix": [[800, 1, 5], [0, 800, 5], [0, 0, 1]]},
        {"width": 10, "height": 10, "camera_matrix": [[800, 0, 5], [0, 800, 5], [0, 0, 1]], "dist_coeffs": [0.1, 0.2, 0.3]},
        {"width": 10, "height": 10, "focal_length_mm": 8, "pixel_size_mm": 0.01, "f_number": 0},
        {"width": 10, "height": 10, "focal_length_mm": 8, "pixel_size_mm": 0.01, "focus_distance_mm": 4},
        {"width": 10, "height": 10},
        {"width": 10, "height": 10, "focal_length_mm": 8, "pixel_size_mm": 0.01, "zoom": 2},
    ],
)
def test_bad_cameras_are_rejected(bad):
    with pytest.raises(CameraError):
        Camera.from_dict(bad)


def test_scaled_camera_samples_the_same_image():
    cam = Camera.javelin(dist_coeffs=DISTORTIONS[1])
    s = cam.scaled(3)
    P = _points(np.random.default_rng(5), 50)
    assert (s.width, s.height) == (1440, 1152)
    assert np.abs(s.project(P) - ((cam.project(P) + 0.5) * 3 - 0.5)).max() < 1e-9
    assert s.fov_horizontal == pytest.approx(cam.fov_horizontal, abs=1e-12)
