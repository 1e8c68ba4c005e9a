"""Hand-eye calibration: exact pose pairs, degenerate motion, and the simulated chessboard run
with 0.3 px of image noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_adapter.calibration import (
    DEFAULT_CAMERA2GRIPPER,
    calibrate_hand_eye,
    check_motion,
    simulate_calibration,
)
from robot_adapter.errors import CalibrationError, DegenerateMotion
from robot_adapter.transforms import (
    invert,
    make_transform,
    rot_z,
    rotation_from_axis_angle,
    rotation_from_rpy,
    transform_distance,
)

X = DEFAULT_CAMERA2GRIPPER
TARGET2WORLD = make_transform(rot_z(0.35), [0.55, 0.38, 0.02])


def _pairs(gripper2world: list[np.ndarray]) -> list[np.ndarray]:
    """target2camera for each gripper pose, exactly consistent with X."""
    return [invert(g @ X) @ TARGET2WORLD for g in gripper2world]


def _gripper_poses(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        R = rotation_from_rpy(math.pi + rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5))
        out.append(make_transform(R, TARGET2WORLD[:3, 3] + [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), 0.45]))
    return out


def test_exact_pairs_give_the_transform_and_zero_residuals():
    G = _gripper_poses(np.random.default_rng(0), 6)
    res = calibrate_hand_eye(G, _pairs(G))
    dt, dr = transform_distance(res.camera2gripper, X)
    assert dt < 1e-9 and dr < 1e-9
    assert res.residuals["target_translation_max"] < 1e-9
    assert res.residuals["axxb_rotation_rms_deg"] < 1e-7
    assert np.abs(res.target2world - TARGET2WORLD).max() < 1e-9
    assert res.n_poses == 6 and res.method == "tsai" and not res.warnings


def test_three_poses_are_enough():
    G = _gripper_poses(np.random.default_rng(1), 3)
    res = calibrate_hand_eye(G, _pairs(G))
    dt, dr = transform_distance(res.camera2gripper, X)
    assert dt < 1e-9 and dr < 1e-9


def test_mismatched_pairs_show_in_the_residuals():
    G = _gripper_poses(np.random.default_rng(2), 6)
    C = _pairs(G)
    C[2], C[3] = C[3], C[2]
    res = calibrate_hand_eye(G, C)
    assert res.residuals["target_translation_max"] > 1e-3
    assert res.warnings


def test_too_few_poses():
    G = _gripper_poses(np.random.default_rng(3), 2)
    with pytest.raises(DegenerateMotion) as ei:
        calibrate_hand_eye(G, _pairs(G))
    assert ei.value.reason == "too_few_poses"
    with pytest.raises(CalibrationError):
        calibrate_hand_eye(G + G[:1], _pairs(G))


def test_pure_translations_are_degenerate():
    R = rotation_from_rpy(math.pi, 0.1, 0.2)
    G = [make_transform(R, [0.5 + dx, 0.4 + dy, 0.45 + dz]) for dx, dy, dz in
         [(0, 0, 0), (0.05, 0, 0), (0, 0.05, 0.01), (0.03, -0.02, 0.04), (-0.04, 0.03, 0)]]
    with pytest.raises(DegenerateMotion, match="pure translation") as ei:
        calibrate_hand_eye(G, _pairs(G))
    assert ei.value.reason == "pure_translation"


def test_rotations_about_parallel_axes_are_degenerate():
    axis = np.array([0.2, -0.1, 1.0])
    base = rotation_from_rpy(math.pi, 0.1, 0.2)
    G = [make_transform(base @ rotation_from_axis_angle(axis, a), [0.5 + 0.03 * k, 0.4 - 0.02 * k, 0.45 + 0.01 * k])
         for k, a in enumerate([0.0, 0.3, -0.5, 0.8, 1.2])]
    with pytest.raises(DegenerateMotion, match="parallel") as ei:
        calibrate_hand_eye(G, _pairs(G))
    assert ei.value.reason == "parallel_axes"
    # one pose rotated about another axis makes it determinate again
    G.append(G[0] @ make_transform(rotation_from_axis_angle([1.0, 0.0, 0.0], 0.4)))
    assert check_motion(G)["axis_spread_deg"] > 5


def test_simulated_calibration_recovers_the_camera_mount():
    run = simulate_calibration(rng=0)
    # the images really carried ~0.3 px of corner noise (warp + detector), not less
    assert 0.25 < run.corner_rms_px < 0.45
    assert run.poses_used >= 10
    assert run.rotation_error_deg < 0.2
    assert run.translation_error < 1e-3
    assert run.result.residuals["target_translation_rms"] < 2e-3
    s = run.summary()
    assert s["translation_error"] == run.translation_error and s["poses_used"] == run.poses_used
