"""Object localization from one image of the part's features, then in the world (equation 4).

The seed locates its part from the centres of the circles on the top face, with the
image-to-model association known. Here: :func:`object_pose_pnp` solves the perspective-n-
point problem for given correspondences — for coplanar features with
``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE)``, which returns both poses of the planar
ambiguity, and a stated rule picks one — and :func:`localize_object` turns the object pose
in the camera into ``object2world = gripper2world @ camera2gripper @ object2camera``.
:func:`detect_blobs` and :func:`associate` find circular features in an image and match
them to predicted positions, for simulated runs.

Choice rule for the planar ambiguity (:func:`object_pose_pnp`), in order:
1. drop solutions that put a feature at or behind the camera (z <= 0);
2. with ``visible_normal`` (the object-frame normal of the side of the feature plane that is
   seen), drop solutions that turn that side away from the camera;
3. if one solution is left, take it (``chosen_by="only_valid"``);
4. if the reprojection RMS of the worse is more than ``ambiguity_ratio`` times the better's
   (and above 0.5 px), take the better (``"reprojection"``);
5. else, with a prior pose, take the solution nearer to it in rotation (``"prior"``);
6. else take the better reprojection and flag the result ``ambiguous``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from planner.camera import Camera
from robot_adapter.errors import LocalizationError
from robot_adapter.transforms import (
    check_transform,
    invert,
    make_transform,
    object2world_from_view,
    rotation_distance,
    rotation_from_rotvec,
)

__all__ = ["PnPSolution", "LocalizationResult", "object_pose_pnp", "localize_object", "detect_blobs", "associate"]


@dataclass
class PnPSolution:
    """One PnP pose: ``object2camera`` (4, 4) and its reprojection RMS (px)."""

    object2camera: np.ndarray
    rms_px: float

    def to_dict(self) -> dict[str, Any]:
        return {"object2camera": self.object2camera.tolist(), "rms_px": self.rms_px}


@dataclass
class LocalizationResult:
    """Result of :func:`localize_object` / :func:`object_pose_pnp`.

    Attributes
    ----------
    object2camera : (4, 4)
    object2world : (4, 4) or None
        Equation 4 (None from :func:`object_pose_pnp`, which knows no robot pose).
    rms_px : float
        Reprojection RMS of the chosen pose (px).
    planar : bool
        Whether the features were coplanar (IPPE, two-fold ambiguity).
    chosen_by : str
        Which rule picked the pose (see the module docstring).
    ambiguous : bool
        True when nothing but a small reprojection difference separated the solutions.
    alternatives : list of PnPSolution
        All candidate poses, the chosen one first.
    n_points : int
    """

    object2camera: np.ndarray
    object2world: np.ndarray | None
    rms_px: float
    planar: bool
    chosen_by: str
    ambiguous: bool
    alternatives: list[PnPSolution] = field(default_factory=list)
    n_points: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "object2camera": self.object2camera.tolist(),
            "object2world": None if self.object2world is None else self.object2world.tolist(),
            "rms_px": self.rms_px,
            "planar": self.planar,
            "chosen_by": self.chosen_by,
            "ambiguous": self.ambiguous,
            "alternatives": [a.to_dict() for a in self.alternatives],
            "n_points": self.n_points,
        }


def _dist(camera: Camera) -> np.ndarray | None:
    return np.asarray(camera.dist_coeffs, dtype=np.float64) if camera.has_distortion else None


def _rms(camera: Camera, obj: np.ndarray, img: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.camera_matrix, _dist(camera))
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def object_pose_pnp(
    camera: Camera,
    object_points: np.ndarray,
    image_points: np.ndarray,
    visible_normal: np.ndarray | None = None,
    prior_object2camera: np.ndarray | None = None,
    ambiguity_ratio: float = 2.0,
) -> LocalizationResult:
    """Object pose in the camera from 2D-3D feature correspondences.

    Parameters
    ----------
    camera : Camera
    object_points : (n, 3)
        Feature positions in the object frame (e.g. circle centres on the top face), n >= 4.
    image_points : (n, 2)
        Their image positions (px), same order.
    visible_normal : (3,), optional
        Object-frame normal of the seen side of the feature plane (planar case).
    prior_object2camera : (4, 4), optional
        Rough expected pose, used only to break a remaining planar ambiguity.
    ambiguity_ratio : float
        Reprojection RMS ratio above which the better solution wins outright.

    Returns
    -------
    LocalizationResult (``object2world`` None)
    """
    obj = np.ascontiguousarray(np.asarray(object_points, dtype=np.float64).reshape(-1, 3))
    img = np.ascontiguousarray(np.asarray(image_points, dtype=np.float64).reshape(-1, 2))
    if len(obj) != len(img):
        raise LocalizationError(f"need one image point per object point, got {len(obj)} and {len(img)}")
    if len(obj) < 4:
        raise LocalizationError(f"object localization needs at least 4 features, got {len(obj)}")
    if not (np.all(np.isfinite(obj)) and np.all(np.isfinite(img))):
        raise LocalizationError("feature coordinates must be finite")
    K, d = camera.camera_matrix, _dist(camera)
    c = obj - obj.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[1] <= 1e-9 * max(sv[0], 1e-300):
        raise LocalizationError("features are collinear: the object pose is undetermined")
    planar = bool(sv[2] <= 1e-9 * sv[0])
    if planar:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, d, flags=cv2.SOLVEPNP_IPPE)
    else:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, d, flags=cv2.SOLVEPNP_SQPNP)
    if not n:
        raise LocalizationError("PnP found no pose for the features")
    sols: list[PnPSolution] = []
    for rv, tv in zip(rvecs, tvecs):
        rv, tv = cv2.solvePnPRefineLM(obj, img, K, d, rv.copy(), tv.copy())
        T = make_transform(rotation_from_rotvec(rv.reshape(3)), tv.reshape(3))
        sols.append(PnPSolution(T, _rms(camera, obj, img, rv, tv)))
    sols.sort(key=lambda s: s.rms_px)
    valid = [s for s in sols if np.all(obj @ s.object2camera[:3, :3].T[:, 2] + s.object2camera[2, 3] > 0)]
    if visible_normal is not None:
        nv = np.asarray(visible_normal, dtype=np.float64).reshape(3)
        cen = obj.mean(axis=0)
        keep = []
        for s in valid:
            R, t = s.object2camera[:3, :3], s.object2camera[:3, 3]
            if (R @ nv) @ (R @ cen + t) < 0:  # seen side faces the camera centre
                keep.append(s)
        valid = keep
    if not valid:
        raise LocalizationError("no PnP solution puts the features in front of the camera with the seen side facing it")
    ambiguous = False
    if len(valid) == 1:
        chosen, rule = valid[0], "only_valid"
    else:
        a, b = valid[0], valid[1]
        if b.rms_px > ambiguity_ratio * a.rms_px and b.rms_px > 0.5:
            chosen, rule = a, "reprojection"
        elif prior_object2camera is not None:
            P = check_transform(prior_object2camera, "prior_object2camera")
            chosen = min(valid, key=lambda s: rotation_distance(s.object2camera[:3, :3], P[:3, :3]))
            rule = "prior"
        else:
            chosen, rule, ambiguous = a, "reprojection", True
    alts = [chosen] + [s for s in sols if s is not chosen]
    return LocalizationResult(chosen.object2camera, None, chosen.rms_px, planar, rule, ambiguous, alts, len(obj))


def localize_object(
    camera: Camera,
    object_points: np.ndarray,
    image_points: np.ndarray,
    gripper2world: np.ndarray,
    camera2gripper: np.ndarray,
    visible_normal: np.ndarray | None = None,
    prior_object2world: np.ndarray | None = None,
    ambiguity_ratio: float = 2.0,
) -> LocalizationResult:
    """Object pose in the world from one view (the seed's equation 4).

    ``object2world = gripper2world @ camera2gripper @ object2camera`` with ``object2camera``
    from :func:`object_pose_pnp`.

    Parameters
    ----------
    camera : Camera
    object_points : (n, 3)
        Features in the object frame (metres if the robot is in metres).
    image_points : (n, 2) px
    gripper2world : (4, 4)
        Gripper pose the robot reports for the image.
    camera2gripper : (4, 4)
        Hand-eye transform (calibrated).
    visible_normal : (3,), optional
        See :func:`object_pose_pnp`.
    prior_object2world : (4, 4), optional
        Rough expected object pose (e.g. "upright on the table"), for the planar ambiguity.

    Returns
    -------
    LocalizationResult
    """
    G = check_transform(gripper2world, "gripper2world")
    X = check_transform(camera2gripper, "camera2gripper")
    prior_o2c = None
    if prior_object2world is not None:
        prior_o2c = invert(G @ X) @ check_transform(prior_object2world, "prior_object2world")
    res = object_pose_pnp(camera, object_points, image_points, visible_normal, prior_o2c, ambiguity_ratio)
    res.object2world = object2world_from_view(G, X, res.object2camera)
    return res


def detect_blobs(
    image: np.ndarray,
    dark: bool = True,
    min_area_px: float = 12.0,
    max_area_px: float = 20000.0,
    min_circularity: float = 0.75,
) -> np.ndarray:
    """Centres (px) of round blobs: dark on light (``dark=True``) or light on dark.

    Otsu threshold, external contours, kept when their area is within bounds and their
    circularity ``4 pi area / perimeter^2`` is at least ``min_circularity``; the centre is the
    grey-level-weighted centroid over the blob's bounding box (sub-pixel). The centroid of a
    circle's image is not exactly the image of its centre under perspective; the bias is
    about ``r^2 tan(tilt) / z`` (small for small circles).

    Returns
    -------
    (m, 2) ndarray of ``(u, v)``
    """
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else np.asarray(image)
    gray = np.asarray(gray, dtype=np.uint8)
    mode = cv2.THRESH_BINARY_INV if dark else cv2.THRESH_BINARY
    _, bw = cv2.threshold(gray, 0, 255, mode + cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(bw, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    out = []
    for cnt in contours:
        area = cv2.contourArea(cnt)
        if not (min_area_px <= area <= max_area_px):
            continue
        per = cv2.arcLength(cnt, True)
        if per <= 0 or 4 * math.pi * area / (per * per) < min_circularity:
            continue
        x, y, w, h = cv2.boundingRect(cnt)
        pad = 2
        x0, y0 = max(0, x - pad), max(0, y - pad)
        x1, y1 = min(gray.shape[1], x + w + pad), min(gray.shape[0], y + h + pad)
        patch = gray[y0:y1, x0:x1].astype(np.float64)
        mask = np.zeros(gray.shape, np.uint8)
        cv2.drawContours(mask, [cnt], -1, 1, thickness=-1)
        mask = cv2.dilate(mask, np.ones((3, 3), np.uint8), iterations=pad)[y0:y1, x0:x1].astype(bool)
        lo, hi = np.percentile(patch, 5), np.percentile(patch, 95)
        wgt = (hi - patch) if dark else (patch - lo)
        wgt = np.clip(wgt, 0, None) * mask
        if wgt.sum() <= 0:
            continue
        vv, uu = np.mgrid[y0:y1, x0:x1]
        out.append([float((wgt * uu).sum() / wgt.sum()), float((wgt * vv).sum() / wgt.sum())])
    return np.array(out).reshape(-1, 2)


def associate(detected: np.ndarray, predicted: np.ndarray, max_distance_px: float = 15.0) -> np.ndarray:
    """Match predicted feature positions to detections (the seed takes this association as
    known; here the prediction comes from a prior pose).

    Returns
    -------
    (n,) int ndarray
        For each predicted point, the index of the matched detection, -1 when none is within
        ``max_distance_px`` or the nearest detection is claimed by a closer prediction.
    """
    D = np.asarray(detected, dtype=np.float64).reshape(-1, 2)
    P = np.asarray(predicted, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(P), -1, dtype=np.int64)
    if len(D) == 0:
        return out
    dist = np.linalg.norm(P[:, None, :] - D[None, :, :], axis=2)
    order = np.argsort(dist, axis=None)
    used_p, used_d = set(), set()
    for flat in order:
        i, j = divmod(int(flat), len(D))
        if dist[i, j] > max_distance_px:
            break
        if i in used_p or j in used_d:
            continue
        out[i] = j
        used_p.add(i)
        used_d.add(j)
    return out
