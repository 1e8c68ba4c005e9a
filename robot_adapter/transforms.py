"""Frames and 4 x 4 homogeneous transforms: the one transform module used everywhere.

Conventions (docs/architecture.md)
----------------------------------
* A transform is a ``(4, 4)`` float64 matrix named ``a2b`` with ``a2b @ p_a = p_b``
  (pytransform3d style): it maps coordinates of a point in frame ``a`` to frame ``b``; its
  rotation's columns are ``a``'s axes expressed in ``b`` and its translation is ``a``'s
  origin in ``b``, i.e. ``a2b`` is also "the pose of ``a`` in ``b``".
* Composition reads right to left along the frame names:
  ``camera2world = gripper2world @ camera2gripper``.
* Rotation angles are radians. ``rpy`` is the URDF/ROS fixed-axis convention:
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

The seed paper's frames (its Appendix): gripper **G**, camera **C** (OpenCV axes: z along
the optical axis, x, y along the image axes), object **O**, robot world **W**. Its matrices
in these names: ``H_gw = gripper2world``, ``H_oc = object2camera``, ``H_cg = camera2gripper``
and ``H_ro = world2object`` (so that its equation 3 composes). Equation 3,
``H_gw = H_ro^-1 H_oc^-1 H_cg^-1``, is :func:`gripper2world_for_view`:
``gripper2world = object2world @ camera2object @ gripper2camera``; equation 4,
``H_ro = H_oc^-1 H_cg^-1 H_gw^-1``, is :func:`object2world_from_view`:
``object2world = gripper2world @ camera2gripper @ object2camera``.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from planner.errors import VisplanError

__all__ = [
    "TransformError",
    "make_transform",
    "translation",
    "rotation_part",
    "translation_part",
    "invert",
    "compose",
    "transform_points",
    "transform_vectors",
    "check_transform",
    "is_rigid",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_from_rpy",
    "rpy_from_rotation",
    "rotation_from_axis_angle",
    "axis_angle_from_rotation",
    "rotation_from_rotvec",
    "rotvec_from_rotation",
    "transform_from_rpy",
    "rotation_angle",
    "rotation_distance",
    "transform_distance",
    "orthonormalize",
    "scale_translation",
    "gripper2world_for_view",
    "object2world_from_view",
    "camera2world_from_gripper",
]


class TransformError(VisplanError):
    """A matrix that is not a usable rigid transform (shape, non-finite, not a rotation)."""

    kind = "bad_transform"


def _vec3(v: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise TransformError(f"{name} must be 3 finite numbers")
    return a


def check_transform(T: np.ndarray, name: str = "transform", tol: float = 1e-6) -> np.ndarray:
    """Validate a rigid 4 x 4 transform and return it as a float64 array.

    Raises :class:`TransformError` (naming ``name``) if the shape is wrong, an entry is not
    finite, the last row is not ``[0, 0, 0, 1]`` or the rotation is not orthonormal with
    determinant +1 within ``tol``.
    """
    A = np.asarray(T, dtype=np.float64)
    if A.shape != (4, 4):
        raise TransformError(f"{name} must be a 4 x 4 matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise TransformError(f"{name} has non-finite entries")
    if np.abs(A[3] - [0.0, 0.0, 0.0, 1.0]).max() > tol:
        raise TransformError(f"{name}: last row must be [0, 0, 0, 1]")
    R = A[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > tol or np.linalg.det(R) < 0:
        raise TransformError(f"{name}: rotation part is not a proper rotation (orthonormal, det +1)")
    return A


def is_rigid(T: np.ndarray, tol: float = 1e-6) -> bool:
    """Whether ``T`` is a rigid 4 x 4 transform within ``tol``."""
    try:
        check_transform(T, tol=tol)
    except TransformError:
        return False
    return True


def make_transform(R: np.ndarray | None = None, t: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """(4, 4) transform from a (3, 3) rotation (default identity) and a (3,) translation."""
    T = np.eye(4)
    if R is not None:
        Rm = np.asarray(R, dtype=np.float64)
        if Rm.shape != (3, 3) or not np.all(np.isfinite(Rm)):
            raise TransformError("rotation must be a finite 3 x 3 matrix")
        T[:3, :3] = Rm
    if t is not None:
        T[:3, 3] = _vec3(t, "translation")
    return T


def translation(t: Sequence[float] | np.ndarray) -> np.ndarray:
    """(4, 4) pure translation by ``t`` (3,)."""
    return make_transform(None, t)


def rotation_part(T: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a transform (a copy)."""
    return np.array(np.asarray(T, dtype=np.float64)[:3, :3])


def translation_part(T: np.ndarray) -> np.ndarray:
    """(3,) translation of a transform (a copy)."""
    return np.array(np.asarray(T, dtype=np.float64)[:3, 3])


def invert(a2b: np.ndarray) -> np.ndarray:
    """``b2a`` from ``a2b`` (closed form for a rigid transform: ``[R^T, -R^T t]``)."""
    A = np.asarray(a2b, dtype=np.float64)
    if A.shape != (4, 4):
        raise TransformError(f"a transform must be 4 x 4, got {A.shape}")
    R, t = A[:3, :3], A[:3, 3]
    B = np.eye(4)
    B[:3, :3] = R.T
    B[:3, 3] = -R.T @ t
    return B


def compose(*transforms: np.ndarray) -> np.ndarray:
    """Product ``T1 @ T2 @ ... @ Tn`` (frames chain right to left); identity when empty."""
    out = np.eye(4)
    for T in transforms:
        A = np.asarray(T, dtype=np.float64)
        if A.shape != (4, 4):
            raise TransformError(f"a transform must be 4 x 4, got {A.shape}")
        out = out @ A
    return out


def transform_points(a2b: np.ndarray, points_a: np.ndarray) -> np.ndarray:
    """Map ``(n, 3)`` points (or one ``(3,)`` point) from frame a to frame b."""
    A = np.asarray(a2b, dtype=np.float64)
    p = np.asarray(points_a, dtype=np.float64)
    out = p.reshape(-1, 3) @ A[:3, :3].T + A[:3, 3]
    return out.reshape(p.shape)


def transform_vectors(a2b: np.ndarray, vectors_a: np.ndarray) -> np.ndarray:
    """Rotate ``(n, 3)`` direction vectors from frame a to frame b (no translation)."""
    A = np.asarray(a2b, dtype=np.float64)
    v = np.asarray(vectors_a, dtype=np.float64)
    return (v.reshape(-1, 3) @ A[:3, :3].T).reshape(v.shape)


def rot_x(a: float) -> np.ndarray:
    """(3, 3) rotation by ``a`` rad about x."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    """(3, 3) rotation by ``a`` rad about y."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """(3, 3) rotation by ``a`` rad about z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (URDF ``rpy``; rad)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def rpy_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """``(roll, pitch, yaw)`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``, pitch in [-pi/2, pi/2].

    The other solution is ``(roll + pi, pi - pitch, yaw + pi)`` (wrapped). At the
    singularity ``|pitch| = pi/2`` roll and yaw are coupled; roll is then set to 0.
    """
    M = np.asarray(R, dtype=np.float64)
    sp = -M[2, 0]
    cp = math.hypot(M[0, 0], M[1, 0])
    pitch = math.atan2(sp, cp)
    if cp > 1e-12:
        roll = math.atan2(M[2, 1], M[2, 2])
        yaw = math.atan2(M[1, 0], M[0, 0])
    else:  # gimbal lock: only yaw - roll (or yaw + roll) is defined
        roll = 0.0
        yaw = math.atan2(-M[0, 1], M[1, 1])
    return roll, pitch, yaw


def transform_from_rpy(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    """(4, 4) from a URDF-style origin: translation ``xyz`` and fixed-axis ``rpy`` (rad)."""
    r, p, y = (float(v) for v in rpy)
    return make_transform(rotation_from_rpy(r, p, y), xyz)


def rotation_from_axis_angle(axis: Sequence[float] | np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` rad about ``axis`` (normalised; Rodrigues' formula)."""
    a = _vec3(axis, "axis")
    n = float(np.linalg.norm(a))
    if n == 0.0:
        raise TransformError("rotation axis must be non-zero")
    k = a / n
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def axis_angle_from_rotation(R: np.ndarray) -> tuple[np.ndarray, float]:
    """``(axis (3,), angle)`` with angle in [0, pi]; axis ``[0, 0, 1]`` for the identity."""
    v = rotvec_from_rotation(R)
    ang = float(np.linalg.norm(v))
    if ang == 0.0:
        return np.array([0.0, 0.0, 1.0]), 0.0
    return v / ang, ang


def rotation_from_rotvec(rotvec: Sequence[float] | np.ndarray) -> np.ndarray:
    """(3, 3) from a rotation vector (axis * angle, rad), as ``cv2.Rodrigues``."""
    v = _vec3(rotvec, "rotation vector")
    ang = float(np.linalg.norm(v))
    if ang == 0.0:
        return np.eye(3)
    return rotation_from_axis_angle(v / ang, ang)


def rotvec_from_rotation(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) (axis * angle, angle in [0, pi]) of a (3, 3) rotation.

    Accurate near 0 and near pi (uses the quaternion via scipy).
    """
    from scipy.spatial.transform import Rotation

    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3) or not np.all(np.isfinite(M)):
        raise TransformError("rotation must be a finite 3 x 3 matrix")
    return Rotation.from_matrix(M).as_rotvec()


def rotation_angle(R: np.ndarray) -> float:
    """Angle (rad, in [0, pi]) of a (3, 3) rotation (accurate for small angles)."""
    return float(np.linalg.norm(rotvec_from_rotation(R)))


def rotation_distance(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle (rad) of the rotation taking ``R1`` to ``R2`` (geodesic distance on SO(3))."""
    return rotation_angle(np.asarray(R1, dtype=np.float64).T @ np.asarray(R2, dtype=np.float64))


def transform_distance(T1: np.ndarray, T2: np.ndarray) -> tuple[float, float]:
    """``(translation distance, rotation angle rad)`` between two poses in the same frame."""
    A = np.asarray(T1, dtype=np.float64)
    B = np.asarray(T2, dtype=np.float64)
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), rotation_distance(A[:3, :3], B[:3, :3])


def scale_translation(a2b: np.ndarray, factor: float) -> np.ndarray:
    """The same transform with its translation multiplied by ``factor``: a change of length
    unit, e.g. ``scale_translation(camera2object_mm, 1e-3)`` gives metres."""
    T = np.array(np.asarray(a2b, dtype=np.float64))
    T[:3, 3] *= float(factor)
    return T


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest proper rotation to a (3, 3) matrix (SVD)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def gripper2world_for_view(
    object2world: np.ndarray, camera2object: np.ndarray, camera2gripper: np.ndarray
) -> np.ndarray:
    """Seed equation 3: the gripper pose that puts the camera at ``camera2object``.

    ``gripper2world = object2world @ camera2object @ gripper2camera`` with
    ``gripper2camera = invert(camera2gripper)`` (the hand-eye transform).

    Parameters
    ----------
    object2world : (4, 4)
        Pose of the object in the robot world (from localization, eq. 4).
    camera2object : (4, 4)
        Chosen camera pose relative to the object (a planned viewpoint), same length unit.
    camera2gripper : (4, 4)
        Hand-eye transform (from hand-eye calibration).

    Returns
    -------
    gripper2world : (4, 4)
    """
    return compose(check_transform(object2world, "object2world"), check_transform(camera2object, "camera2object"),
                   invert(check_transform(camera2gripper, "camera2gripper")))


def object2world_from_view(
    gripper2world: np.ndarray, camera2gripper: np.ndarray, object2camera: np.ndarray
) -> np.ndarray:
    """Seed equation 4: the object pose in the world from one view of it.

    ``object2world = gripper2world @ camera2gripper @ object2camera``.

    Parameters
    ----------
    gripper2world : (4, 4)
        Gripper pose the robot reports for the view.
    camera2gripper : (4, 4)
        Hand-eye transform.
    object2camera : (4, 4)
        Object pose seen by the camera (extrinsics from PnP on the object's features).

    Returns
    -------
    object2world : (4, 4)
    """
    return compose(check_transform(gripper2world, "gripper2world"), check_transform(camera2gripper, "camera2gripper"),
                   check_transform(object2camera, "object2camera"))


def camera2world_from_gripper(gripper2world: np.ndarray, camera2gripper: np.ndarray) -> np.ndarray:
    """``camera2world = gripper2world @ camera2gripper``."""
    return compose(check_transform(gripper2world, "gripper2world"), check_transform(camera2gripper, "camera2gripper"))
