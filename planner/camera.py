"""Pinhole camera model with optional OpenCV lens distortion and a thin-lens focus model.

Conventions
-----------
* Camera frame: OpenCV, origin at the lens centre (projection centre), ``z`` forward along
  the optical axis, ``x`` right, ``y`` down (the image ``u`` axis is ``x``, ``v`` is ``y``).
* Pixel coordinates: OpenCV, the centre of pixel ``(col, row)`` is at ``(u, v) = (col, row)``,
  so the image covers ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``.
* Transforms are 4 x 4 homogeneous matrices named ``a2b`` with ``a2b @ p_a = p_b``;
  :func:`look_at` returns ``camera2object`` (columns of its rotation are the camera's
  x, y, z axes expressed in the object frame, its translation the eye point).
* Lens quantities (focal length, circle of confusion, focus distance, depth-of-field limits)
  are in millimetres, as photographers state them, and carry a ``_mm`` suffix. Scene
  distances handed to :meth:`Camera.in_focus` are converted with its ``unit_mm`` argument.

The default camera, :meth:`Camera.javelin`, models the seed paper's Javelin CCD, 480 x 384
pixels. The paper gives no sensor size or lens; the model assumes a 1/2-inch-format sensor
(6.4 mm x 4.8 mm, so the 480 x 384 array has 13.33 um x 12.5 um, non-square pixels, as CCDs of
that generation had) behind a 16 mm C-mount lens at f/5.6 focused at 250 mm (about the
standoff of the built-in Figure-9 scene, whose workspace reaches 235 mm above the target),
with a permissible circle of confusion of 0.025 mm (two pixels): depth of field 221.6 mm to
286.7 mm. Fields of view 22.6 deg x 17.1 deg.

The camera's physical body (:class:`CameraBody`, optional on a :class:`Camera`) is a box
behind the optical centre and a lens cylinder along the optical axis ending at the optical
centre, sized in metres in the OpenCV camera frame. :data:`DEFAULT_CAMERA_BODY` (a compact
industrial CCD camera with a C-mount lens, 50 x 45 x 70 mm body, lens 14 mm radius and 30 mm
long) is the body of :meth:`Camera.javelin` and the one truth for the robot side too
(``robot_adapter.solids`` takes its default camera solids from it). The viewpoint search
(``planner.viewpoints``) keeps this body clear of the part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from planner.errors import VisplanError

__all__ = ["CameraError", "BodySolid", "CameraBody", "DEFAULT_CAMERA_BODY", "Camera", "look_at", "optical_axis_error"]

_DIST_LENGTHS = (0, 4, 5, 8, 12)


class CameraError(VisplanError):
    """Camera parameters that cannot be used (non-positive sizes, bad matrix, bad pose).

    ``kind`` is one of ``"bad_camera"``, ``"bad_pose"``.
    """

    kind = "bad_camera"


@dataclass(frozen=True, eq=False)
class BodySolid:
    """A solid rigidly attached to the camera (its mount, the gripper it rides on, ...).

    Attributes
    ----------
    name : str
        What it is (``"moving_jaw"``, ...).
    shape : str
        ``"box"`` (centred on its frame) or ``"cylinder"`` (centred, axis along its ``z``).
    dims : tuple of float
        Box ``(size_x, size_y, size_z)``; cylinder ``(radius, length)``; m.
    origin : (4, 4) ndarray
        ``solid2camera``: its centre frame in the OpenCV camera frame, translation in m.
    """

    name: str
    shape: str
    dims: tuple[float, ...]
    origin: np.ndarray

    def __post_init__(self) -> None:
        if self.shape not in ("box", "cylinder"):
            raise CameraError(f"an attached solid is a 'box' or a 'cylinder', got {self.shape!r}")
        try:
            dims = tuple(float(v) for v in self.dims)
        except (TypeError, ValueError) as e:
            raise CameraError(f"bad dims of attached solid {self.name!r}: {e}") from e
        if len(dims) != (3 if self.shape == "box" else 2) or not all(math.isfinite(v) and v > 0 for v in dims):
            raise CameraError(f"attached {self.shape} {self.name!r} needs "
                              f"{'three sizes' if self.shape == 'box' else 'radius and length'} > 0 (m), got {dims}")
        T = _as_float_array(self.origin, (4, 4), f"origin of attached solid {self.name!r}")
        R = T[:3, :3]
        if not (np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
                and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0])):
            raise CameraError(f"origin of attached solid {self.name!r} must be a rigid transform")
        T = T.copy()
        T.setflags(write=False)
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "origin", T)

    def corners(self) -> np.ndarray:
        """(k, 3) points in the camera frame (m) whose convex hull contains the solid (a
        cylinder's circumscribed 16-gon prism)."""
        if self.shape == "box":
            h = np.asarray(self.dims) / 2.0
            pts = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        else:
            r, length = self.dims
            a = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
            rc = r / math.cos(math.pi / 16)
            ring = np.column_stack([rc * np.cos(a), rc * np.sin(a)])
            pts = np.vstack([np.column_stack([ring, np.full(16, z)]) for z in (-length / 2, length / 2)])
        return pts @ self.origin[:3, :3].T + self.origin[:3, 3]

    def to_dict(self) -> dict[str, Any]:
        """``{"name", "shape", "dims", "origin"}`` (m; origin a nested 4 x 4 list)."""
        return {"name": self.name, "shape": self.shape, "dims": list(self.dims), "origin": self.origin.tolist()}

    @classmethod
    def from_dict(cls, d: Any) -> "BodySolid":
        """From the keys of :meth:`to_dict` (all required)."""
        keys = {"name", "shape", "dims", "origin"}
        if not isinstance(d, dict) or set(d) != keys:
            raise CameraError(f"an attached solid needs exactly the keys {sorted(keys)}")
        try:
            return cls(d["name"], d["shape"], tuple(d["dims"]), np.asarray(d["origin"], dtype=np.float64))
        except (TypeError, ValueError) as e:
            if isinstance(e, CameraError):
                raise
            raise CameraError(f"bad attached solid: {e}") from e

    def __eq__(self, other: object) -> bool:
        return isinstance(other, BodySolid) and self.to_dict() == other.to_dict()

    __hash__ = object.__hash__


@dataclass(frozen=True)
class CameraBody:
    """The camera's physical body: a box behind the optical centre and a lens cylinder.

    Sizes are in **metres**, in the OpenCV camera frame (origin at the optical centre, ``z``
    forward along the optical axis). The lens is a cylinder of radius ``lens_radius`` on the
    optical axis from ``z = -lens_length`` to ``z = 0`` (it ends at the optical centre); the
    body is a box of ``body_size = (sx, sy, sz)`` centred on the axis, from
    ``z = -lens_length - sz`` to ``z = -lens_length``.

    Attributes
    ----------
    body_size : (3,) tuple of float
        Box size along camera x (right), y (down), z (optical axis), m.
    lens_radius : float
        Lens radius, m.
    lens_length : float
        Lens length along the optical axis, m.
    attachments : tuple of BodySolid
        Further solids rigidly fixed to the camera (e.g. the gripper the camera is mounted
        on, as ``robot_adapter.solids.tool_attachments`` gives them), camera frame, m.
    """

    body_size: tuple[float, float, float]
    lens_radius: float
    lens_length: float
    attachments: tuple[BodySolid, ...] = ()

    def __post_init__(self) -> None:
        try:
            size = tuple(float(v) for v in self.body_size)
        except (TypeError, ValueError) as e:
            raise CameraError(f"body_size must be three numbers (m): {e}") from e
        if len(size) != 3:
            raise CameraError(f"body_size must be three numbers (m), got {len(size)}")
        vals = (*size, float(self.lens_radius), float(self.lens_length))
        if not all(math.isfinite(v) and v > 0 for v in vals):
            raise CameraError("camera body sizes (body_size, lens_radius, lens_length) must be "
                              f"positive finite numbers of metres, got {vals}")
        object.__setattr__(self, "body_size", size)
        object.__setattr__(self, "lens_radius", float(self.lens_radius))
        object.__setattr__(self, "lens_length", float(self.lens_length))
        att = tuple(a if isinstance(a, BodySolid) else BodySolid.from_dict(a) for a in self.attachments)
        object.__setattr__(self, "attachments", att)

    def box_origin(self) -> np.ndarray:
        """(4, 4) ``box2camera``: the body box's centre frame in the camera frame (m; axes
        those of the camera)."""
        T = np.eye(4)
        T[2, 3] = -self.lens_length - self.body_size[2] / 2.0
        return T

    def lens_origin(self) -> np.ndarray:
        """(4, 4) ``lens2camera``: the lens cylinder's centre frame (its axis is ``z``, the
        optical axis), m."""
        T = np.eye(4)
        T[2, 3] = -self.lens_length / 2.0
        return T

    @property
    def roll_radius(self) -> float:
        """Radius (m) of the cylinder about the optical axis that the box and lens sweep over
        every roll: the larger of the box's half xy diagonal and the lens radius."""
        sx, sy, _ = self.body_size
        return max(math.hypot(sx / 2.0, sy / 2.0), self.lens_radius)

    def with_attachments(self, attachments: Sequence[BodySolid]) -> "CameraBody":
        """The same box and lens with ``attachments`` added to its own."""
        return replace(self, attachments=(*self.attachments, *attachments))

    @property
    def depth(self) -> float:
        """Length (m) of the whole body behind the optical centre (lens plus box)."""
        return self.lens_length + self.body_size[2]

    def to_dict(self) -> dict[str, Any]:
        """``{"body_size": [sx, sy, sz], "lens_radius", "lens_length"}``, m (the keys of a
        robot description's ``camera`` entry)."""
        out: dict[str, Any] = {"body_size": list(self.body_size), "lens_radius": self.lens_radius,
                               "lens_length": self.lens_length}
        if self.attachments:
            out["attachments"] = [a.to_dict() for a in self.attachments]
        return out

    @classmethod
    def from_dict(cls, d: Any) -> "CameraBody":
        """From the keys of :meth:`to_dict` (``body_size``, ``lens_radius``, ``lens_length``
        required, metres; ``attachments`` optional)."""
        if not isinstance(d, dict):
            raise CameraError("a camera body must be a JSON object")
        keys = {"body_size", "lens_radius", "lens_length"}
        if not keys <= set(d) <= keys | {"attachments"}:
            raise CameraError(f"a camera body needs the keys {sorted(keys)} (and optionally "
                              f"attachments), got {sorted(d)}")
        att = d.get("attachments") or []
        if not isinstance(att, list):
            raise CameraError("camera body attachments must be a list")
        try:
            return cls(tuple(d["body_size"]), d["lens_radius"], d["lens_length"],
                       tuple(BodySolid.from_dict(a) for a in att))
        except TypeError as e:
            raise CameraError(f"bad camera body: {e}") from e


#: The built-in camera body (m): 50 x 45 x 70 mm box and a 14 mm radius, 30 mm lens, a
#: compact industrial CCD camera with a C-mount lens (plausible sizes, not measured). The
#: body of :meth:`Camera.javelin` and the robot side's default camera solids.
DEFAULT_CAMERA_BODY = CameraBody((0.05, 0.045, 0.07), 0.014, 0.03)


def _body(b: CameraBody | dict[str, Any] | None) -> CameraBody | None:
    return b if b is None or isinstance(b, CameraBody) else CameraBody.from_dict(b)


def _as_float_array(x: Any, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if shape is not None and a.shape != shape:
        raise CameraError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CameraError(f"{name} must be finite")
    return a


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera: image size, intrinsics, optional distortion, and lens for focus.

    Build one with :meth:`from_sensor` (focal length and pixel size in mm),
    :meth:`from_matrix` (a 3 x 3 camera matrix in px) or :meth:`javelin` (the default).

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    K : (3, 3) ndarray
        Camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels (no skew).
    dist_coeffs : (k,) ndarray
        OpenCV distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4]]])``,
        k in {0, 4, 5, 8, 12}; empty for an ideal pinhole.
    focal_length_mm : float
        Lens focal length (mm); used by the thin-lens depth of field.
    pixel_size_mm : (2,) ndarray
        Pixel pitch (mm) along x and y; ``fx = focal_length_mm / pixel_size_mm[0]``.
    f_number : float
        Aperture f-number N.
    focus_distance_mm : float
        Distance (mm) from the lens to the plane in focus.
    coc_mm : float
        Permissible circle of confusion (mm) on the sensor.
    name : str
        Free label.
    body : CameraBody or None
        The physical body (box and lens, m), or None when unknown (then the viewpoint
        search does not check it against the part).
    """

    width: int
    height: int
    K: np.ndarray
    dist_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    focal_length_mm: float = 16.0
    pixel_size_mm: np.ndarray = field(default_factory=lambda: np.array([0.0125, 0.0125]))
    f_number: float = 4.0
    focus_distance_mm: float = 500.0
    coc_mm: float = 0.025
    name: str = "camera"
    body: CameraBody | None = None

    def __post_init__(self) -> None:
        w, h = int(self.width), int(self.height)
        if w != self.width or h != self.height or w <= 0 or h <= 0:
            raise CameraError(f"image size must be positive integers, got {self.width} x {self.height}")
        object.__setattr__(self, "width", w)
        object.__setattr__(self, "height", h)
        K = _as_float_array(self.K, (3, 3), "camera matrix K")
        if K[0, 1] != 0.0 or K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
            raise CameraError("camera matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CameraError("focal lengths fx, fy in the camera matrix must be positive")
        K = K.copy()
        K.setflags(write=False)
        object.__setattr__(self, "K", K)
        d = _as_float_array(self.dist_coeffs, None, "dist_coeffs").reshape(-1)
        if d.size not in _DIST_LENGTHS:
            raise CameraError(f"dist_coeffs must have 0, 4, 5, 8 or 12 entries, got {d.size}")
        if d.size and not np.any(d):
            d = np.zeros(0)
        d = d.copy()
        d.setflags(write=False)
        object.__setattr__(self, "dist_coeffs", d)
        ps = _as_float_array(self.pixel_size_mm, None, "pixel_size_mm").reshape(-1)
        if ps.size == 1:
            ps = np.repeat(ps, 2)
        if ps.shape != (2,) or np.any(ps <= 0):
            raise CameraError("pixel_size_mm must be one or two positive numbers")
        ps = ps.copy()
        ps.setflags(write=False)
        object.__setattr__(self, "pixel_size_mm", ps)
        for nm in ("focal_length_mm", "f_number", "focus_distance_mm", "coc_mm"):
            v = float(getattr(self, nm))
            if not (math.isfinite(v) and v > 0):
                raise CameraError(f"{nm} must be a positive finite number, got {v}")
            object.__setattr__(self, nm, v)
        if self.focus_distance_mm <= self.focal_length_mm:
            raise CameraError("focus_distance_mm must exceed the focal length")
        if self.body is not None and not isinstance(self.body, CameraBody):
            object.__setattr__(self, "body", CameraBody.from_dict(self.body))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_sensor(
        cls,
        width: int,
        height: int,
        focal_length_mm: float,
        pixel_size_mm: float | Sequence[float],
        principal_point: Sequence[float] | None = None,
        dist_coeffs: Sequence[float] = (),
        f_number: float = 4.0,
        focus_distance_mm: float = 500.0,
        coc_mm: float | None = None,
        name: str = "camera",
        body: CameraBody | dict[str, Any] | None = None,
    ) -> "Camera":
        """Camera from focal length and pixel pitch (both mm).

        ``principal_point`` (px) defaults to the image centre ``((w-1)/2, (h-1)/2)``;
        ``coc_mm`` defaults to two pixel pitches (the larger one); ``body`` (m, a
        :class:`CameraBody` or its dict) defaults to none.
        """
        ps = np.broadcast_to(np.asarray(pixel_size_mm, dtype=np.float64).reshape(-1), (2,)).copy()
        if np.any(ps <= 0) or focal_length_mm <= 0:
            raise CameraError("focal_length_mm and pixel_size_mm must be positive")
        cx, cy = principal_point if principal_point is not None else ((width - 1) / 2.0, (height - 1) / 2.0)
        K = np.array([[focal_length_mm / ps[0], 0.0, cx], [0.0, focal_length_mm / ps[1], cy], [0.0, 0.0, 1.0]])
        return cls(
            width=width,
            height=height,
            K=K,
            dist_coeffs=np.asarray(dist_coeffs, dtype=np.float64),
            focal_length_mm=focal_length_mm,
            pixel_size_mm=ps,
            f_number=f_number,
            focus_distance_mm=focus_distance_mm,
            coc_mm=float(coc_mm) if coc_mm is not None else 2.0 * float(ps.max()),
            name=name,
            body=_body(body),
        )

    @classmethod
    def from_matrix(
        cls,
        width: int,
        height: int,
        camera_matrix: Any,
        dist_coeffs: Sequence[float] = (),
        focal_length_mm: float | None = None,
        pixel_size_mm: float | Sequence[float] | None = None,
        f_number: float = 4.0,
        focus_distance_mm: float = 500.0,
        coc_mm: float | None = None,
        name: str = "camera",
        body: CameraBody | dict[str, Any] | None = None,
    ) -> "Camera":
        """Camera from a 3 x 3 camera matrix (px).

        The lens focal length is needed only for the depth of field; give it, or the pixel
        pitch (then ``f = fx * pixel_size``); with neither, a 0.0125 mm pitch is assumed.
        ``body`` (m) defaults to none.
        """
        K = _as_float_array(camera_matrix, (3, 3), "camera_matrix")
        if pixel_size_mm is None and focal_length_mm is None:
            pixel_size_mm = 0.0125
        if focal_length_mm is None:
            ps = np.broadcast_to(np.asarray(pixel_size_mm, dtype=np.float64).reshape(-1), (2,)).copy()
            focal_length_mm = float(K[0, 0] * ps[0])
        else:
            if pixel_size_mm is None:
                ps = np.array([focal_length_mm / K[0, 0], focal_length_mm / K[1, 1]])
            else:
                ps = np.broadcast_to(np.asarray(pixel_size_mm, dtype=np.float64).reshape(-1), (2,)).copy()
        return cls(
            width=width,
            height=height,
            K=K,
            dist_coeffs=np.asarray(dist_coeffs, dtype=np.float64),
            focal_length_mm=float(focal_length_mm),
            pixel_size_mm=ps,
            f_number=f_number,
            focus_distance_mm=focus_distance_mm,
            coc_mm=float(coc_mm) if coc_mm is not None else 2.0 * float(np.max(ps)),
            name=name,
            body=_body(body),
        )

    @classmethod
    def javelin(cls, **overrides: Any) -> "Camera":
        """The default camera: the seed's Javelin CCD, 480 x 384 px (see the module docstring).

        1/2-inch format (6.4 mm x 4.8 mm) so pixels are 0.013333 mm x 0.0125 mm
        (``fx = 1200``, ``fy = 1280`` px); 16 mm lens at f/5.6 focused at 250 mm; circle of
        confusion 0.025 mm; body :data:`DEFAULT_CAMERA_BODY`. Keyword overrides go to
        :meth:`from_sensor` (``body=None`` for a camera without a body).
        """
        kw: dict[str, Any] = dict(
            width=480,
            height=384,
            focal_length_mm=16.0,
            pixel_size_mm=(6.4 / 480.0, 4.8 / 384.0),
            f_number=5.6,
            focus_distance_mm=250.0,
            coc_mm=0.025,
            name="javelin-480x384",
            body=DEFAULT_CAMERA_BODY,
        )
        kw.update(overrides)
        return cls.from_sensor(**kw)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description; :meth:`from_dict` reads it back."""
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "camera_matrix": self.K.tolist(),
            "dist_coeffs": self.dist_coeffs.tolist(),
            "focal_length_mm": self.focal_length_mm,
            "pixel_size_mm": self.pixel_size_mm.tolist(),
            "f_number": self.f_number,
            "focus_distance_mm": self.focus_distance_mm,
            "coc_mm": self.coc_mm,
            "body": None if self.body is None else self.body.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Camera":
        """Camera from a dict: either ``camera_matrix`` or ``focal_length_mm`` + ``pixel_size_mm``.

        Keys: ``width``, ``height`` (required), ``camera_matrix`` (3 x 3 nested list, px),
        ``focal_length_mm``, ``pixel_size_mm`` (number or pair), ``principal_point`` (px),
        ``dist_coeffs``, ``f_number``, ``focus_distance_mm``, ``coc_mm``, ``name``,
        ``body`` (:meth:`CameraBody.to_dict`, m; null or left out: no body).
        """
        if not isinstance(d, dict):
            raise CameraError("a camera description must be a JSON object")
        known = {"name", "width", "height", "camera_matrix", "dist_coeffs", "focal_length_mm",
                 "pixel_size_mm", "principal_point", "f_number", "focus_distance_mm", "coc_mm", "body"}
        unknown = set(d) - known
        if unknown:
            raise CameraError(f"unknown camera keys: {sorted(unknown)}")
        if "width" not in d or "height" not in d:
            raise CameraError("a camera description needs width and height (px)")
        common = {k: d[k] for k in ("f_number", "focus_distance_mm", "coc_mm", "name", "body") if k in d}
        try:
            if "camera_matrix" in d:
                return cls.from_matrix(
                    d["width"], d["height"], d["camera_matrix"], dist_coeffs=d.get("dist_coeffs", ()),
                    focal_length_mm=d.get("focal_length_mm"), pixel_size_mm=d.get("pixel_size_mm"), **common)
            if "focal_length_mm" not in d or "pixel_size_mm" not in d:
                raise CameraError("give camera_matrix, or focal_length_mm and pixel_size_mm")
            return cls.from_sensor(
                d["width"], d["height"], d["focal_length_mm"], d["pixel_size_mm"],
                principal_point=d.get("principal_point"), dist_coeffs=d.get("dist_coeffs", ()), **common)
        except (TypeError, ValueError) as e:
            if isinstance(e, CameraError):
                raise
            raise CameraError(f"bad camera description: {e}") from e

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Camera) and self.to_dict() == other.to_dict()

    __hash__ = object.__hash__

    def with_lens(self, **changes: Any) -> "Camera":
        """A copy with lens settings changed (``f_number``, ``focus_distance_mm``, ``coc_mm``...)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ intrinsics
    @property
    def camera_matrix(self) -> np.ndarray:
        """(3, 3) camera matrix K in pixels (a copy)."""
        return np.array(self.K)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        return self.dist_coeffs.size > 0

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels, the order OpenCV takes."""
        return (self.width, self.height)

    def _coeffs12(self) -> np.ndarray:
        d = np.zeros(12)
        d[: self.dist_coeffs.size] = self.dist_coeffs
        return d

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Apply the OpenCV distortion model to normalized coordinates.

        Parameters
        ----------
        xy : (n, 2) ndarray
            Ideal normalized image coordinates ``(x/z, y/z)``.

        Returns
        -------
        (n, 2) ndarray
            Distorted normalized coordinates (before the camera matrix).
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return xy.copy()
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = self._coeffs12()
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        r4 = r2 * r2
        r6 = r4 * r2
        radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6)
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4
        return np.column_stack([xd, yd])

    def undistort_normalized(self, xy_d: np.ndarray, iterations: int = 30) -> np.ndarray:
        """Invert :meth:`distort_normalized` (Newton's method, numerical Jacobian).

        Parameters
        ----------
        xy_d : (n, 2) ndarray
            Distorted normalized coordinates.

        Returns
        -------
        (n, 2) ndarray
            Ideal normalized coordinates ``(x/z, y/z)``; residual below ~1e-12 for the
            moderate distortion of real lenses.
        """
        xy_d = np.asarray(xy_d, dtype=np.float64).reshape(-1, 2)
        if not self.has_distortion:
            return xy_d.copy()
        xy = xy_d.copy()
        h = 1e-7
        for _ in range(iterations):
            f = self.distort_normalized(xy) - xy_d
            if np.max(np.abs(f), initial=0.0) < 1e-14:
                break
            fx_p = self.distort_normalized(xy + [h, 0.0])
            fx_m = self.distort_normalized(xy - [h, 0.0])
            fy_p = self.distort_normalized(xy + [0.0, h])
            fy_m = self.distort_normalized(xy - [0.0, h])
            j00, j10 = ((fx_p - fx_m) / (2 * h)).T
            j01, j11 = ((fy_p - fy_m) / (2 * h)).T
            det = j00 * j11 - j01 * j10
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)
            dx = (j11 * f[:, 0] - j01 * f[:, 1]) / det
            dy = (-j10 * f[:, 0] + j00 * f[:, 1]) / det
            xy -= np.column_stack([dx, dy])
        return xy

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Project points given in the camera frame to pixels.

        Parameters
        ----------
        points_camera : (n, 3) ndarray
            Points in the camera frame (scene units; only ratios matter).

        Returns
        -------
        (n, 2) ndarray
            Pixel coordinates ``(u, v)``, OpenCV convention (agrees with
            ``cv2.projectPoints`` with zero rotation and translation). Points with
            ``z <= 0`` (at or behind the projection centre) give NaN.
        """
        p = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[:, :2] / z[:, None]
        xy[z <= 0] = np.nan
        xy = self.distort_normalized(xy)
        return np.column_stack([self.K[0, 0] * xy[:, 0] + self.K[0, 2], self.K[1, 1] * xy[:, 1] + self.K[1, 2]])

    def project_from(self, camera2object: np.ndarray, points_object: np.ndarray) -> np.ndarray:
        """Project points given in the object frame for a camera at ``camera2object``.

        Parameters
        ----------
        camera2object : (4, 4) ndarray
            Camera pose in the object frame.
        points_object : (n, 3) ndarray

        Returns
        -------
        (n, 2) ndarray
            Pixels, NaN for points behind the camera.
        """
        T = _as_float_array(camera2object, (4, 4), "camera2object")
        R, t = T[:3, :3], T[:3, 3]
        p = np.asarray(points_object, dtype=np.float64).reshape(-1, 3)
        return self.project((p - t) @ R)  # R^T (p - t), row-wise

    def normalized_from_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """(n, 2) pixels -> (n, 2) ideal normalized coordinates (distortion removed)."""
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        xy_d = np.column_stack([(uv[:, 0] - self.K[0, 2]) / self.K[0, 0], (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]])
        return self.undistort_normalized(xy_d)

    def pixel_rays(self, pixels: np.ndarray | None = None) -> np.ndarray:
        """Back-projected rays through pixels, in the camera frame.

        Parameters
        ----------
        pixels : (n, 2) ndarray, optional
            Pixel coordinates ``(u, v)``; default: every pixel centre in row-major order
            (``n = width * height``, row ``v`` outer, column ``u`` inner).

        Returns
        -------
        (n, 3) ndarray
            Unit direction vectors (z > 0) from the projection centre.
        """
        if pixels is None:
            vv, uu = np.mgrid[0 : self.height, 0 : self.width]
            pixels = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
        xy = self.normalized_from_pixels(pixels)
        d = np.column_stack([xy, np.ones(len(xy))])
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def in_image(self, pixels: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """(n,) bool: pixel coordinates inside the image, at least ``margin_px`` from its edge.

        The image covers ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``; NaN is outside.
        """
        uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        with np.errstate(invalid="ignore"):
            return (
                (uv[:, 0] >= -0.5 + margin_px)
                & (uv[:, 0] <= self.width - 0.5 - margin_px)
                & (uv[:, 1] >= -0.5 + margin_px)
                & (uv[:, 1] <= self.height - 0.5 - margin_px)
            )

    # ------------------------------------------------------------------ field of view
    def _fov(self, axis: int) -> float:
        if axis == 0:
            pts = np.array([[-0.5, self.cy], [self.width - 0.5, self.cy]])
        else:
            pts = np.array([[self.cx, -0.5], [self.cx, self.height - 0.5]])
        xy = self.normalized_from_pixels(pts)
        return float(math.atan(-xy[0, axis]) + math.atan(xy[1, axis]))

    @property
    def fov_horizontal(self) -> float:
        """Horizontal field of view (rad): angle between the rays through the left and right
        image edges (at ``v = cy``); ``2 atan(w / 2 fx)`` for a centred ideal pinhole."""
        return self._fov(0)

    @property
    def fov_vertical(self) -> float:
        """Vertical field of view (rad), through the top and bottom edges at ``u = cx``."""
        return self._fov(1)

    # ------------------------------------------------------------------ focus
    @property
    def hyperfocal_distance_mm(self) -> float:
        """Hyperfocal distance H = f^2 / (N c) + f (mm)."""
        f = self.focal_length_mm
        return f * f / (self.f_number * self.coc_mm) + f

    def depth_of_field(self, focus_distance_mm: float | None = None) -> tuple[float, float]:
        """Near and far limits (mm from the lens) of acceptable focus, thin-lens formulas.

        With hyperfocal distance ``H = f^2/(N c) + f`` and focus distance ``s``:
        ``near = s (H - f) / (H + s - 2 f)``, ``far = s (H - f) / (H - s)`` for ``s < H``,
        else ``far = inf``.

        Parameters
        ----------
        focus_distance_mm : float, optional
            Focus distance (mm); default the camera's ``focus_distance_mm``.

        Returns
        -------
        (near_mm, far_mm) : tuple of float
        """
        s = self.focus_distance_mm if focus_distance_mm is None else float(focus_distance_mm)
        f = self.focal_length_mm
        if not (s > f):
            raise CameraError("the focus distance must exceed the focal length")
        H = self.hyperfocal_distance_mm
        near = s * (H - f) / (H + s - 2.0 * f)
        far = s * (H - f) / (H - s) if s < H else math.inf
        return near, far

    def in_focus(self, depths: np.ndarray, unit_mm: float = 1.0) -> np.ndarray:
        """(n,) bool: depths (distance along the optical axis, scene units) within the depth
        of field; ``unit_mm`` is the length of one scene unit in mm (1 for mm, 1000 for m)."""
        near, far = self.depth_of_field()
        d = np.asarray(depths, dtype=np.float64) * unit_mm
        return (d >= near) & (d <= far)

    def scaled(self, factor: int) -> "Camera":
        """The same camera sampled ``factor`` times finer in each direction (for supersampling):
        ``factor * width`` x ``factor * height`` pixels, same field of view, no distortion
        change (distortion acts on normalized coordinates)."""
        factor = int(factor)
        if factor < 1:
            raise CameraError("the scale factor must be a positive integer")
        K = np.array(self.K)
        K[0, 0] *= factor
        K[1, 1] *= factor
        K[0, 2] = (K[0, 2] + 0.5) * factor - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * factor - 0.5
        return replace(self, width=self.width * factor, height=self.height * factor, K=K,
                       pixel_size_mm=self.pixel_size_mm / factor)


def look_at(
    eye: np.ndarray,
    target: np.ndarray,
    roll: float = 0.0,
    up_hint: np.ndarray | None = None,
) -> np.ndarray:
    """Camera pose with the optical axis from ``eye`` through ``target``.

    At ``roll = 0`` the image's "up" (camera ``-y``) is the projection of ``up_hint`` on the
    image plane; ``roll`` then turns the camera about its optical axis (right-handed about
    camera ``+z``: ``R = R0 @ Rz(roll)``). This free roll is the degree of freedom the robot
    adapter searches to reach a pose within the joint limits.

    Parameters
    ----------
    eye : (3,) ndarray
        Camera centre in the object frame (object units).
    target : (3,) ndarray
        Point the optical axis passes through (object frame).
    roll : float
        Rotation about the optical axis (rad).
    up_hint : (3,) ndarray, optional
        Object-frame direction that should appear "up" in the image; default ``+z``, or
        ``+y`` when the view is (nearly) along ``z``.

    Returns
    -------
    camera2object : (4, 4) ndarray
        Columns 0-2 of the rotation are the camera x (right), y (down), z (forward) axes in
        the object frame; column 3 is ``eye``.
    """
    e = _as_float_array(eye, (3,), "eye")
    t = _as_float_array(target, (3,), "target")
    d = t - e
    n = float(np.linalg.norm(d))
    if not n > 0.0 or n < 1e-12 * max(1.0, float(np.abs(e).max()), float(np.abs(t).max())):
        raise CameraError("look_at: eye and target coincide", kind="bad_pose")
    z = d / n
    if up_hint is None:
        up = np.array([0.0, 0.0, 1.0])
        if abs(z[2]) > 0.999:
            up = np.array([0.0, 1.0, 0.0])
    else:
        up = _as_float_array(up_hint, (3,), "up_hint")
        un = float(np.linalg.norm(up))
        if un == 0.0:
            raise CameraError("look_at: up_hint must be non-zero", kind="bad_pose")
        up = up / un
    up_perp = up - np.dot(up, z) * z
    upn = float(np.linalg.norm(up_perp))
    if upn < 1e-9:
        raise CameraError("look_at: up_hint is parallel to the viewing direction", kind="bad_pose")
    y0 = -up_perp / upn
    x0 = np.cross(y0, z)
    x0 /= np.linalg.norm(x0)
    y0 = np.cross(z, x0)
    c, s = math.cos(roll), math.sin(roll)
    x = c * x0 + s * y0
    y = -s * x0 + c * y0
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, e
    return T


def optical_axis_error(camera2object: np.ndarray, target: np.ndarray) -> float:
    """Relative distance of ``target`` from the optical axis of a camera at ``camera2object``.

    Returns ``|lateral offset| / |target - eye|`` (dimensionless; 0 means the axis passes
    exactly through the target); ``inf`` when the target is behind the camera.
    """
    T = _as_float_array(camera2object, (4, 4), "camera2object")
    p = T[:3, :3].T @ (_as_float_array(target, (3,), "target") - T[:3, 3])
    r = float(np.linalg.norm(p))
    if r == 0.0:
        return 0.0
    if p[2] <= 0:
        return math.inf
    return float(np.hypot(p[0], p[1]) / r)
