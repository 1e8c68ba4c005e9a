"""Hand-eye calibration (Tsai–Lenz through OpenCV) and a simulated calibration run.

The robot holds the camera (eye-in-hand). For pose pairs ``(gripper2world_i,
target2camera_i)`` — the gripper pose the robot reports and the calibration target's pose
seen by the camera (``solvePnP``) — the unknown ``camera2gripper = X`` satisfies
``A_ij X = X B_ij`` with gripper motions ``A_ij = inv(gripper2world_i) @ gripper2world_j`` and
camera motions ``B_ij = target2camera_i @ inv(target2camera_j)``. OpenCV's
``cv2.calibrateHandEye`` (``CALIB_HAND_EYE_TSAI``, Tsai & Lenz 1989, the seed's Ref. 13)
solves it from at least three poses whose motions rotate about non-parallel axes.

The simulated run (:func:`simulate_calibration`) moves the simulated CRR to poses looking
at a chessboard, renders each image with :mod:`planner.render` (with pixel noise), detects
the corners (``cv2.findChessboardCorners`` + ``cornerSubPix``), gets the board pose with
``solvePnP`` and calibrates. Lengths are metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import cv2
import numpy as np

from planner.camera import Camera, look_at
from planner.render import Scene, checkerboard_object, render
from robot_adapter.backend import SimulatedCRR
from robot_adapter.description import RobotDescription, load_robot
from robot_adapter.errors import CalibrationError, DegenerateMotion, Unreachable
from robot_adapter.kinematics import Kinematics
from robot_adapter.trajectory import ViewTarget, view_program
from robot_adapter.transforms import (
    check_transform,
    invert,
    make_transform,
    orthonormalize,
    rot_z,
    rotation_angle,
    rotation_from_rotvec,
    rotation_from_rpy,
    rotvec_from_rotation,
    transform_distance,
)

__all__ = [
    "HandEyeResult",
    "calibrate_hand_eye",
    "check_motion",
    "ChessboardDetection",
    "detect_chessboard",
    "board_pose_pnp",
    "CalibrationRun",
    "simulate_calibration",
    "DEFAULT_CAMERA2GRIPPER",
]

_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}

#: The simulation's true camera mount: camera 55 mm beside and 40 mm behind the tool
#: centre point (towards the flange), optical axis about 5.5 deg off the tool axis, image
#: rows turned 69 deg from the gripper's x axis.
DEFAULT_CAMERA2GRIPPER = make_transform(rotation_from_rpy(0.05, -0.08, 1.2), [0.055, -0.02, -0.04])


@dataclass
class HandEyeResult:
    """Result of :func:`calibrate_hand_eye`.

    Attributes
    ----------
    camera2gripper : (4, 4)
        The hand-eye transform X.
    target2world : (4, 4)
        The calibration target's pose in the world implied by X (mean over the poses).
    method : str
    n_poses : int
    residuals : dict
        ``target_translation_rms`` / ``_max`` (m) and ``target_rotation_rms_deg`` / ``_max_deg``:
        scatter of ``gripper2world_i @ X @ target2camera_i`` about its mean (0 for perfect data);
        ``axxb_translation_rms`` (m) and ``axxb_rotation_rms_deg``: ``A X`` vs ``X B`` over
        consecutive motions; ``angle_mismatch_max_deg``: largest difference between the
        rotation angles of a gripper motion and the matching camera motion (they are equal
        for consistent data; a large value means mismatched pairs or a bad detection).
    per_pose : list of dict
        ``translation`` (m) and ``rotation_deg`` of each pose's target2world from the mean.
    warnings : list of str
    """

    camera2gripper: np.ndarray
    target2world: np.ndarray
    method: str
    n_poses: int
    residuals: dict[str, float]
    per_pose: list[dict[str, float]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "camera2gripper": self.camera2gripper.tolist(),
            "target2world": self.target2world.tolist(),
            "method": self.method,
            "n_poses": self.n_poses,
            "residuals": dict(self.residuals),
            "per_pose": list(self.per_pose),
            "warnings": list(self.warnings),
        }


def check_motion(
    gripper2world: Sequence[np.ndarray],
    min_rotation_deg: float = 2.0,
    min_axis_angle_deg: float = 5.0,
) -> dict[str, float]:
    """Check that gripper motions determine a hand-eye transform.

    Uses all relative motions ``A_ij = inv(G_i) G_j``. Raises :class:`DegenerateMotion` with
    ``reason="too_few_poses"`` for fewer than 3 poses, ``"pure_translation"`` when no motion
    rotates by at least ``min_rotation_deg``, ``"parallel_axes"`` when the rotation axes of
    all rotating motions lie within ``min_axis_angle_deg`` of one line (the rotation about
    that axis, and the translation along it, would be undetermined).

    Returns
    -------
    dict
        ``max_rotation_deg`` and ``axis_spread_deg`` (the angle, from the singular values of
        the stacked axes, by which they leave the best common line).
    """
    G = [check_transform(T, f"gripper2world[{i}]") for i, T in enumerate(gripper2world)]
    if len(G) < 3:
        raise DegenerateMotion(f"hand-eye calibration needs at least 3 poses, got {len(G)}", reason="too_few_poses")
    axes = []
    max_rot = 0.0
    for i in range(len(G)):
        for j in range(i + 1, len(G)):
            v = rotvec_from_rotation(G[i][:3, :3].T @ G[j][:3, :3])
            ang = float(np.linalg.norm(v))
            max_rot = max(max_rot, ang)
            if ang >= math.radians(min_rotation_deg):
                axes.append(v / ang)
    if not axes:
        raise DegenerateMotion(
            f"degenerate motion: the gripper poses differ by pure translations (largest relative rotation "
            f"{math.degrees(max_rot):.3g} deg < {min_rotation_deg} deg); rotate the gripper between poses "
            f"about at least two different axes", reason="pure_translation")
    s = np.linalg.svd(np.array(axes), compute_uv=False)
    spread = math.degrees(math.asin(min(1.0, float(s[1] / s[0])))) if len(s) > 1 else 0.0
    if spread < min_axis_angle_deg:
        raise DegenerateMotion(
            f"degenerate motion: all gripper rotations are about parallel axes (spread {spread:.3g} deg < "
            f"{min_axis_angle_deg} deg), which leaves the rotation about that axis and the offset along it "
            f"undetermined; rotate about at least two non-parallel axes", reason="parallel_axes")
    return {"max_rotation_deg": math.degrees(max_rot), "axis_spread_deg": spread}


def _mean_pose(Ts: list[np.ndarray]) -> np.ndarray:
    R = orthonormalize(sum(T[:3, :3] for T in Ts))
    return make_transform(R, np.mean([T[:3, 3] for T in Ts], axis=0))


def calibrate_hand_eye(
    gripper2world: Sequence[np.ndarray],
    target2camera: Sequence[np.ndarray],
    method: str = "tsai",
    min_rotation_deg: float = 2.0,
    min_axis_angle_deg: float = 5.0,
) -> HandEyeResult:
    """Eye-in-hand calibration: ``camera2gripper`` from pose pairs.

    Parameters
    ----------
    gripper2world : sequence of (4, 4)
        Gripper poses reported by the robot (world = robot base), metres.
    target2camera : sequence of (4, 4)
        Calibration-target poses in the camera frame (from ``solvePnP``), metres.
    method : str
        ``"tsai"`` (Tsai–Lenz, default), ``"park"``, ``"horaud"``, ``"andreff"`` or
        ``"daniilidis"`` (OpenCV's methods).
    min_rotation_deg, min_axis_angle_deg : float
        Degeneracy thresholds, see :func:`check_motion`.

    Returns
    -------
    HandEyeResult

    Raises
    ------
    DegenerateMotion
        Fewer than 3 poses, pure translations, or parallel rotation axes.
    CalibrationError
        Mismatched input lengths or bad matrices.
    """
    if method not in _METHODS:
        raise CalibrationError(f"unknown hand-eye method {method!r}; use one of {sorted(_METHODS)}")
    if len(gripper2world) != len(target2camera):
        raise CalibrationError(
            f"need one target2camera per gripper2world, got {len(gripper2world)} and {len(target2camera)}")
    G = [check_transform(T, f"gripper2world[{i}]") for i, T in enumerate(gripper2world)]
    C = [check_transform(T, f"target2camera[{i}]") for i, T in enumerate(target2camera)]
    motion = check_motion(G, min_rotation_deg, min_axis_angle_deg)
    R, t = cv2.calibrateHandEye(
        [g[:3, :3] for g in G], [g[:3, 3].reshape(3, 1) for g in G],
        [c[:3, :3] for c in C], [c[:3, 3].reshape(3, 1) for c in C], method=_METHODS[method])
    if R is None or not np.all(np.isfinite(R)) or not np.all(np.isfinite(t)):
        raise CalibrationError("cv2.calibrateHandEye failed to return a transform")
    X = make_transform(orthonormalize(R), np.asarray(t, dtype=np.float64).reshape(3))
    # residuals: the target must be fixed in the world
    tw = [g @ X @ c for g, c in zip(G, C)]
    mean = _mean_pose(tw)
    per = []
    for T in tw:
        dt, dr = transform_distance(T, mean)
        per.append({"translation": dt, "rotation_deg": math.degrees(dr)})
    ax_t, ax_r, mism = [], [], []
    for i in range(len(G) - 1):
        A = invert(G[i]) @ G[i + 1]
        B = C[i] @ invert(C[i + 1])
        dt, dr = transform_distance(A @ X, X @ B)
        ax_t.append(dt)
        ax_r.append(math.degrees(dr))
        mism.append(abs(math.degrees(rotation_angle(A[:3, :3]) - rotation_angle(B[:3, :3]))))
    tt = np.array([p["translation"] for p in per])
    rr = np.array([p["rotation_deg"] for p in per])
    residuals = {
        "target_translation_rms": float(np.sqrt(np.mean(tt**2))),
        "target_translation_max": float(tt.max()),
        "target_rotation_rms_deg": float(np.sqrt(np.mean(rr**2))),
        "target_rotation_max_deg": float(rr.max()),
        "axxb_translation_rms": float(np.sqrt(np.mean(np.square(ax_t)))),
        "axxb_rotation_rms_deg": float(np.sqrt(np.mean(np.square(ax_r)))),
        "angle_mismatch_max_deg": float(max(mism)),
        "max_rotation_deg": motion["max_rotation_deg"],
        "axis_spread_deg": motion["axis_spread_deg"],
    }
    warnings = []
    if residuals["angle_mismatch_max_deg"] > 1.0:
        warnings.append(
            f"a gripper motion and its camera motion differ in rotation angle by "
            f"{residuals['angle_mismatch_max_deg']:.3g} deg: pose pairs mismatched or a target pose is wrong")
    return HandEyeResult(X, mean, method, len(G), residuals, per, warnings)


# ---------------------------------------------------------------------- chessboard
@dataclass
class ChessboardDetection:
    """Detected inner corners, in the order of ``object_points``.

    Attributes
    ----------
    image_points : (n, 2) px
    object_points : (n, 3)
        ``(i * square, j * square, 0)`` in the board frame.
    """

    image_points: np.ndarray
    object_points: np.ndarray


def _board_points(pattern: tuple[int, int], square: float) -> np.ndarray:
    i, j = np.meshgrid(np.arange(pattern[0]), np.arange(pattern[1]))
    return np.column_stack([i.ravel() * square, j.ravel() * square, np.zeros(i.size)])


def detect_chessboard(
    image: np.ndarray,
    pattern: tuple[int, int],
    square: float,
    camera: Camera,
    subpix_window: int = 5,
) -> ChessboardDetection | None:
    """Find the inner corners of a chessboard and put them in board order.

    ``cv2.findChessboardCorners`` then ``cv2.cornerSubPix``. OpenCV's corner order may start
    at any end of the grid; the order is fixed by fitting each of the four grid symmetries
    with ``solvePnP``, dropping those that put the camera behind the board (the pattern is on
    the board frame's +z side, as :func:`planner.render.checkerboard_object` draws it; the
    mirrored orders fit only from behind) and keeping the one whose square between corners
    (0,0), (1,0), (0,1), (1,1) is dark, as the board's. Needs ``pattern[0] + pattern[1]`` odd
    to be unambiguous.

    Parameters
    ----------
    image : (H, W, 3) RGB or (H, W) uint8
    pattern : (cols, rows) inner corners
    square : float
        Square size (m).
    camera : Camera

    Returns
    -------
    ChessboardDetection or None when the board is not found.
    """
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    ok, corners = cv2.findChessboardCorners(gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    corners = cv2.cornerSubPix(gray, corners, (subpix_window, subpix_window), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)).reshape(-1, 2)
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2)
    obj = _board_points(pattern, square)
    best = None
    for flip_r in (False, True):
        for flip_c in (False, True):
            g = grid[::-1] if flip_r else grid
            g = g[:, ::-1] if flip_c else g
            pts = np.ascontiguousarray(g.reshape(-1, 2), dtype=np.float64)
            ok, rvec, tvec = cv2.solvePnP(obj, pts, camera.camera_matrix, _dist(camera), flags=cv2.SOLVEPNP_IPPE)
            if not ok:
                continue
            proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.camera_matrix, _dist(camera))
            rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - pts) ** 2, axis=1))))
            T_bc = make_transform(rotation_from_rotvec(rvec.reshape(3)), tvec.reshape(3))
            if T_bc[:3, 2] @ T_bc[:3, 3] >= 0:  # printed (+z) side must face the camera
                continue
            m1 = _quad_mean(gray, [g[0, 0], g[0, 1], g[1, 1], g[1, 0]])
            m2 = _quad_mean(gray, [g[0, 1], g[0, 2], g[1, 2], g[1, 1]])
            dark = m1 < m2
            key = (dark, -rms)
            if best is None or key > best[0]:
                best = (key, pts)
    if best is None or best[0][1] < -2.0:
        return None
    return ChessboardDetection(best[1], obj)


def _quad_mean(gray: np.ndarray, quad: list[np.ndarray]) -> float:
    """Mean grey level inside a quadrilateral (its corners shrunk 25 % towards its centre)."""
    q = np.array(quad, dtype=np.float64)
    c = q.mean(axis=0)
    q = c + 0.75 * (q - c)
    mask = np.zeros(gray.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.rint(q).astype(np.int32), 1)
    vals = gray[mask.astype(bool)]
    return float(vals.mean()) if vals.size else float(gray[int(round(c[1])), int(round(c[0]))])


def _dist(camera: Camera) -> np.ndarray | None:
    return np.asarray(camera.dist_coeffs, dtype=np.float64) if camera.has_distortion else None


def board_pose_pnp(detection: ChessboardDetection, camera: Camera) -> tuple[np.ndarray, float]:
    """``target2camera`` (4, 4) of a detected planar board, and the reprojection RMS (px).

    ``solvePnP`` with IPPE (planar), refined by Levenberg–Marquardt.
    """
    K, d = camera.camera_matrix, _dist(camera)
    ok, rvec, tvec = cv2.solvePnP(detection.object_points, detection.image_points, K, d, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("solvePnP failed on the chessboard corners")
    rvec, tvec = cv2.solvePnPRefineLM(detection.object_points, detection.image_points, K, d, rvec, tvec)
    proj, _ = cv2.projectPoints(detection.object_points, rvec, tvec, K, d)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - detection.image_points) ** 2, axis=1))))
    return make_transform(rotation_from_rotvec(rvec.reshape(3)), tvec.reshape(3)), rms


# ---------------------------------------------------------------------- simulated run
@dataclass
class CalibrationRun:
    """Outcome of :func:`simulate_calibration`.

    Attributes
    ----------
    result : HandEyeResult
    true_camera2gripper : (4, 4)
    rotation_error_deg : float
        Angle between the estimated and the true camera2gripper rotation.
    translation_error : float
        Distance (m) between the estimated and the true camera2gripper translation.
    corner_rms_px : float
        RMS distance of the detected corners from their true projections (px): the
        pixel noise the run actually had.
    pnp_rms_px : list of float
        Reprojection RMS of each view's solvePnP (px).
    poses_used : int
    poses_skipped : dict
        Candidate poses dropped: ``outside_image`` (board not inside the image with room for
        its border), ``unreachable`` (IK), ``not_detected`` (chessboard not found).
    images : list of (H, W, 3) uint8
        The rendered images (when ``keep_images``).
    gripper2world : list of (4, 4)
    target2camera : list of (4, 4)
    board2world : (4, 4)
    timings : dict
        Seconds spent rendering, detecting and calibrating.
    """

    result: HandEyeResult
    true_camera2gripper: np.ndarray
    rotation_error_deg: float
    translation_error: float
    corner_rms_px: float
    pnp_rms_px: list[float]
    poses_used: int
    poses_skipped: dict[str, int]
    images: list[np.ndarray]
    gripper2world: list[np.ndarray]
    target2camera: list[np.ndarray]
    board2world: np.ndarray
    timings: dict[str, float]

    def summary(self) -> dict[str, Any]:
        """JSON-serialisable summary (no images)."""
        return {
            "rotation_error_deg": self.rotation_error_deg,
            "translation_error": self.translation_error,
            "translation_error_unit": "m",
            "corner_rms_px": self.corner_rms_px,
            "pnp_rms_px_max": max(self.pnp_rms_px) if self.pnp_rms_px else None,
            "poses_used": self.poses_used,
            "poses_skipped": dict(self.poses_skipped),
            "camera2gripper": self.result.camera2gripper.tolist(),
            "true_camera2gripper": self.true_camera2gripper.tolist(),
            "residuals": dict(self.result.residuals),
            "timings": dict(self.timings),
        }


def _calibration_views(
    rng: np.random.Generator,
    n: int,
    centre: np.ndarray,
    distance: tuple[float, float],
    tilt_deg: tuple[float, float],
    roll_deg: float,
) -> list[np.ndarray]:
    """Candidate camera2world poses on a spherical cap above ``centre``."""
    out = []
    for k in range(n):
        az = 2 * math.pi * (k + rng.uniform(-0.3, 0.3)) / n
        tilt = math.radians(rng.uniform(*tilt_deg))
        d = rng.uniform(*distance)
        eye = centre + d * np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
        aim = centre + np.append(rng.uniform(-0.004, 0.004, 2), 0.0)
        out.append(look_at(eye, aim, roll=math.radians(rng.uniform(-roll_deg, roll_deg)), up_hint=np.array([0.0, 1.0, 0.0])))
    return out


def simulate_calibration(
    robot: RobotDescription | None = None,
    camera: Camera | None = None,
    camera2gripper: np.ndarray = DEFAULT_CAMERA2GRIPPER,
    board2world: np.ndarray | None = None,
    pattern: tuple[int, int] = (9, 6),
    square: float = 0.010,
    n_poses: int = 12,
    noise_px: float = 0.3,
    intensity_noise: float = 2.0,
    psf_sigma_px: float = 0.8,
    supersample: int = 2,
    distance: tuple[float, float] = (0.38, 0.46),
    tilt_deg: tuple[float, float] = (25.0, 45.0),
    roll_deg: float = 40.0,
    method: str = "tsai",
    joint_noise: float = 0.0,
    rng: np.random.Generator | int | None = 0,
    keep_images: bool = False,
) -> CalibrationRun:
    """Simulated hand-eye calibration of the camera on the CRR.

    1. Camera poses on a cap above the board (distance, tilt from vertical and image roll
       drawn at random, azimuths spread round the board) are turned into gripper poses with
       the *true* ``camera2gripper`` and solved with the closed-form IK; candidates that are
       unreachable or would not show the whole board are dropped and more drawn until
       ``n_poses`` are found. A joint program through them runs on :class:`SimulatedCRR`.
       Oblique views (25-45 deg) matter: a planar board's tilt is poorly determined by PnP
       in a narrow (22 deg) field of view seen head-on, and those errors, times the lever
       arm, become hand-eye translation errors.
    2. At each reached pose the image of the chessboard is rendered with
       :func:`planner.render.render`: ``supersample`` x ``supersample`` samples per pixel,
       an optical blur of ``psf_sigma_px``, a smooth random geometric warp of ``noise_px``
       RMS (so the corners' true image positions carry about ``noise_px`` of error; this is
       the "0.3 px" noise) and Gaussian intensity noise of ``intensity_noise`` grey levels.
    3. Corners: ``findChessboardCorners`` + ``cornerSubPix``; board pose: ``solvePnP`` (IPPE +
       LM refinement); then :func:`calibrate_hand_eye` with the gripper poses the robot
       reported.

    Returns
    -------
    CalibrationRun
        With the errors against the true transform and the corner noise actually present.
    """
    import time

    gen = np.random.default_rng(rng)
    robot = robot if robot is not None else load_robot("crr")
    camera = camera if camera is not None else Camera.javelin()
    X_true = check_transform(camera2gripper, "camera2gripper")
    kin = Kinematics(robot)
    if board2world is None:
        board2world = make_transform(rot_z(0.35), [0.55, 0.38, 0.02])
    B2W = check_transform(board2world, "board2world")
    centre_b = np.array([(pattern[0] - 1) * square / 2, (pattern[1] - 1) * square / 2, 0.0])
    centre = B2W[:3, :3] @ centre_b + B2W[:3, 3]
    obj = _board_points(pattern, square)
    obj_w = obj @ B2W[:3, :3].T + B2W[:3, 3]
    views: list[ViewTarget] = []
    skipped = {"outside_image": 0, "unreachable": 0, "not_detected": 0}
    margin = 2 * square * camera.fx / distance[0]  # room for the outer squares and border
    for attempt in range(8):
        if len(views) >= n_poses:
            break
        for c2w in _calibration_views(gen, n_poses, centre, distance, tilt_deg, roll_deg):
            if len(views) >= n_poses:
                break
            uv = camera.project_from(c2w, obj_w)
            if not np.all(camera.in_image(uv, margin_px=margin)):
                skipped["outside_image"] += 1
                continue
            try:
                q = kin.inverse(c2w @ invert(X_true))
            except Unreachable:
                skipped["unreachable"] += 1
                continue
            views.append(ViewTarget(f"cal{len(views)}", q))
    sim = SimulatedCRR(robot, camera2gripper=X_true, joint_noise=joint_noise, rng=gen)
    program = view_program(kin, sim.joint_state(), views, X_true, approach_distance=0.0, dwell=0.2)
    report = sim.execute(program)
    scene = Scene([checkerboard_object(B2W, pattern, square)])
    G, C, pnp, imgs, errs = [], [], [], [], []
    t_render = t_detect = 0.0
    for v in report.views:
        c2w = v.camera2world
        t0 = time.perf_counter()
        img = render(camera, c2w, scene, supersample=supersample, psf_sigma_px=psf_sigma_px, warp_px=noise_px,
                     noise_sigma=intensity_noise, edges=False, depth_cue=0.0, rng=gen)
        t1 = time.perf_counter()
        det = detect_chessboard(img, pattern, square, camera)
        if det is None:
            skipped["not_detected"] += 1
            t_detect += time.perf_counter() - t1
            continue
        T_t2c, rms = board_pose_pnp(det, camera)
        t_detect += time.perf_counter() - t1
        t_render += t1 - t0
        truth = camera.project_from(c2w, det.object_points @ B2W[:3, :3].T + B2W[:3, 3])
        errs.append(np.sum((det.image_points - truth) ** 2, axis=1))
        G.append(v.gripper2world)
        C.append(T_t2c)
        pnp.append(rms)
        if keep_images:
            imgs.append(img)
    t0 = time.perf_counter()
    res = calibrate_hand_eye(G, C, method=method)
    t_cal = time.perf_counter() - t0
    dt, dr = transform_distance(res.camera2gripper, X_true)
    return CalibrationRun(
        result=res,
        true_camera2gripper=X_true,
        rotation_error_deg=math.degrees(dr),
        translation_error=dt,
        corner_rms_px=float(np.sqrt(np.mean(np.concatenate(errs)))) if errs else float("nan"),
        pnp_rms_px=pnp,
        poses_used=len(G),
        poses_skipped=skipped,
        images=imgs,
        gripper2world=G,
        target2camera=C,
        board2world=B2W,
        timings={"render_s": t_render, "detect_pnp_s": t_detect, "calibrate_s": t_cal},
    )
