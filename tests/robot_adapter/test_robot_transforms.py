"""robot_adapter.transforms: the 4 x 4 transform module and the seed's equations 3 and 4."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from robot_adapter.transforms import (
    TransformError,
    axis_angle_from_rotation,
    camera2world_from_gripper,
    check_transform,
    compose,
    gripper2world_for_view,
    invert,
    make_transform,
    object2world_from_view,
    orthonormalize,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle,
    rotation_distance,
    rotation_from_axis_angle,
    rotation_from_rotvec,
    rotation_from_rpy,
    rotvec_from_rotation,
    rpy_from_rotation,
    transform_distance,
    transform_from_rpy,
    transform_points,
    transform_vectors,
)


def _random_transform(rng: np.random.Generator) -> np.ndarray:
    return make_transform(rotation_from_rotvec(rng.normal(size=3)), rng.normal(size=3))


def test_invert_and_compose():
    rng = np.random.default_rng(0)
    for _ in range(50):
        A, B = _random_transform(rng), _random_transform(rng)
        assert np.abs(invert(A) @ A - np.eye(4)).max() < 1e-14
        assert np.abs(invert(A) - np.linalg.inv(A)).max() < 1e-13
        assert np.abs(compose(A, B) - A @ B).max() < 1e-15
        p = rng.normal(size=(5, 3))
        assert np.abs(transform_points(compose(A, B), p) - transform_points(A, transform_points(B, p))).max() < 1e-13
        assert np.abs(transform_vectors(A, p) - p @ A[:3, :3].T).max() < 1e-15
    assert np.array_equal(compose(), np.eye(4))
    assert transform_points(A, np.zeros(3)).shape == (3,)


def test_elementary_rotations_are_right_handed():
    assert np.allclose(rot_z(math.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(rot_x(math.pi / 2) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(rot_y(math.pi / 2) @ [0, 0, 1], [1, 0, 0])


def test_rpy_round_trip_and_convention():
    rng = np.random.default_rng(1)
    for _ in range(200):
        r, p, y = rng.uniform(-math.pi, math.pi), rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)
        R = rotation_from_rpy(r, p, y)
        assert np.abs(R - rot_z(y) @ rot_y(p) @ rot_x(r)).max() < 1e-15
        r2, p2, y2 = rpy_from_rotation(R)
        assert np.abs(rotation_from_rpy(r2, p2, y2) - R).max() < 1e-14
        assert abs(p2 - p) < 1e-12
    # gimbal lock still reproduces the rotation
    R = rotation_from_rpy(0.3, math.pi / 2, -0.4)
    assert np.abs(rotation_from_rpy(*rpy_from_rotation(R)) - R).max() < 1e-12


def test_axis_angle_rotvec_against_opencv_rodrigues():
    rng = np.random.default_rng(2)
    for _ in range(100):
        v = rng.normal(size=3)
        v *= rng.uniform(0, math.pi) / np.linalg.norm(v)
        R_cv, _ = cv2.Rodrigues(v)
        assert np.abs(rotation_from_rotvec(v) - R_cv).max() < 1e-14
        assert np.abs(rotvec_from_rotation(R_cv) - v).max() < 1e-10
        ax, ang = axis_angle_from_rotation(R_cv)
        assert np.abs(rotation_from_axis_angle(ax, ang) - R_cv).max() < 1e-13
        assert rotation_angle(R_cv) == pytest.approx(np.linalg.norm(v), abs=1e-12)
    assert rotation_angle(rot_z(1e-9)) == pytest.approx(1e-9, rel=1e-6)
    assert rotation_distance(rot_x(0.2), rot_x(0.5)) == pytest.approx(0.3, abs=1e-14)
    assert transform_distance(make_transform(rot_y(0.1), [1, 2, 3]), make_transform(None, [1, 2, 5])) == pytest.approx((2.0, 0.1))
    R = rotation_from_rpy(0.1, 0.2, 0.3) + 1e-4
    Q = orthonormalize(R)
    assert np.abs(Q.T @ Q - np.eye(3)).max() < 1e-14 and np.linalg.det(Q) > 0


def test_check_transform_rejects_bad_matrices():
    with pytest.raises(TransformError):
        check_transform(np.eye(3))
    with pytest.raises(TransformError):
        check_transform(np.diag([1.0, 1.0, -1.0, 1.0]))  # reflection
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(TransformError):
        check_transform(bad)
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(TransformError, match="camera2object"):
        check_transform(bad, "camera2object")
    with pytest.raises(TransformError):
        check_transform(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_equation3_puts_the_camera_at_the_planned_pose():
    rng = np.random.default_rng(3)
    for _ in range(20):
        object2world, camera2object, camera2gripper = (_random_transform(rng) for _ in range(3))
        gripper2world = gripper2world_for_view(object2world, camera2object, camera2gripper)
        camera2world = camera2world_from_gripper(gripper2world, camera2gripper)
        # the camera sits where planned relative to the object
        assert np.abs(invert(object2world) @ camera2world - camera2object).max() < 1e-12
        # a point seen by the camera lands where the object says it is
        p_obj = rng.normal(size=3)
        p_cam = transform_points(invert(camera2object), p_obj)
        assert np.abs(transform_points(camera2world, p_cam) - transform_points(object2world, p_obj)).max() < 1e-12


def test_equation4_inverts_equation3():
    rng = np.random.default_rng(4)
    for _ in range(20):
        object2world, camera2object, camera2gripper = (_random_transform(rng) for _ in range(3))
        gripper2world = gripper2world_for_view(object2world, camera2object, camera2gripper)
        back = object2world_from_view(gripper2world, camera2gripper, invert(camera2object))
        assert np.abs(back - object2world).max() < 1e-12
    # seed notation: H_gw = H_ro^-1 H_oc^-1 H_cg^-1 with H_ro = world2object,
    # H_oc = object2camera, H_cg = camera2gripper
    H_ro, H_oc, H_cg = invert(object2world), invert(camera2object), camera2gripper
    H_gw = np.linalg.inv(H_ro) @ np.linalg.inv(H_oc) @ np.linalg.inv(H_cg)
    assert np.abs(H_gw - gripper2world_for_view(object2world, camera2object, camera2gripper)).max() < 1e-12
    assert np.abs(transform_from_rpy([1, 2, 3], [0.1, 0.2, 0.3]) - make_transform(rotation_from_rpy(0.1, 0.2, 0.3), [1, 2, 3])).max() == 0
