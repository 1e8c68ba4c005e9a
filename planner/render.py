"""Ray-cast renderer of synthetic camera images, and the seen fraction of a target.

What a :class:`~planner.camera.Camera` at pose ``camera2object`` sees of a scene of meshes
(each with its own colour, or a texture: a function of the hit point) and a planar target
polygon (drawn in its own colour): Lambertian shading with a headlight (a light at the
camera), optional supersampling, pixel noise and a smooth geometric "warp" noise (a random
sub-pixel displacement of the sampling rays, for synthetic calibration images whose feature
positions carry a known pixel-level error).

Ray casting uses trimesh's embree intersector (``trimesh.ray.ray_pyembree``) when embreex is
installed, else its pure-numpy fallback. Embree works in float32, so it is used only to pick
the first triangle a ray hits; the hit distance is then recomputed in float64 from that
triangle's plane. The target polygon is intersected analytically (ray-plane intersection and
an exact point-in-polygon test) in float64, so a target lying on a face of the occluder mesh
(as the seed's target does) is seen there, not hidden by its own face.

All geometry is in the object frame (the part's units); ``camera2object`` is a 4 x 4 pose in
the OpenCV camera convention (z forward, x right, y down). Images are ``(H, W, 3)`` uint8,
RGB channel order (:func:`encode_png` converts for OpenCV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon as _ShPolygon

from planner.camera import Camera, CameraError

__all__ = [
    "SceneObject",
    "TargetPolygon",
    "Scene",
    "scene_for",
    "RenderLayers",
    "SeenFraction",
    "BACKGROUND",
    "TARGET",
    "render",
    "render_layers",
    "render_png",
    "encode_png",
    "seen_fraction",
    "measure_seen",
    "checkerboard_texture",
    "checkerboard_object",
]

BACKGROUND = -1
"""Label of a sample that hits nothing."""
TARGET = -2
"""Label of a sample whose first hit is the target polygon."""

Texture = Callable[[np.ndarray], np.ndarray]
"""A texture: ``(m, 3)`` hit points (object frame) -> ``(m, 3)`` RGB in [0, 255]."""

_PALETTE = [
    (170, 178, 190),
    (120, 150, 200),
    (200, 180, 120),
    (140, 190, 150),
    (190, 140, 170),
]
_DEFAULT_TARGET_COLOR = (235, 70, 40)
_DEFAULT_BACKGROUND = (28, 30, 38)


def _rgb(c: Sequence[float], name: str) -> np.ndarray:
    a = np.asarray(c, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > 255):
        raise CameraError(f"{name} must be an RGB triple in [0, 255]", kind="bad_render")
    return a


@dataclass
class SceneObject:
    """One mesh of a scene.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Triangles in the object frame.
    color : (3,) RGB in [0, 255]
        Base colour (ignored where ``texture`` is given).
    texture : callable, optional
        ``(m, 3)`` hit points (object frame) -> ``(m, 3)`` RGB in [0, 255].
    lit : bool
        Shade with the headlight (``True``) or show the colour as is.
    name : str
    """

    mesh: trimesh.Trimesh
    color: Sequence[float] = _PALETTE[0]
    texture: Texture | None = None
    lit: bool = True
    name: str = "mesh"


@dataclass
class TargetPolygon:
    """A planar target polygon, drawn in its own colour.

    Attributes
    ----------
    polygon : (n, 3) ndarray
        Outer loop, counter-clockwise seen from the front (object frame).
    holes : sequence of (k, 3) ndarrays
        Hole loops in the same plane.
    color : (3,) RGB
    two_sided : bool
        Also seen from behind its plane (default: front side only).
    """

    polygon: np.ndarray
    holes: Sequence[np.ndarray] = ()
    color: Sequence[float] = _DEFAULT_TARGET_COLOR
    two_sided: bool = False

    def __post_init__(self) -> None:
        P = np.asarray(self.polygon, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3 or not np.all(np.isfinite(P)):
            raise CameraError("target polygon must be an (n >= 3, 3) finite array", kind="bad_render")
        self.polygon = P
        self.holes = [np.asarray(h, dtype=np.float64).reshape(-1, 3) for h in self.holes]
        # Newell normal
        nrm = np.zeros(3)
        Q = np.roll(P, -1, axis=0)
        nrm[0] = np.sum((P[:, 1] - Q[:, 1]) * (P[:, 2] + Q[:, 2]))
        nrm[1] = np.sum((P[:, 2] - Q[:, 2]) * (P[:, 0] + Q[:, 0]))
        nrm[2] = np.sum((P[:, 0] - Q[:, 0]) * (P[:, 1] + Q[:, 1]))
        n = float(np.linalg.norm(nrm))
        if n <= 1e-300:
            raise CameraError("target polygon has zero area", kind="bad_render")
        self.normal = nrm / n
        self.origin = P.mean(axis=0)
        a = P[int(np.argmax(np.linalg.norm(P - self.origin, axis=1)))] - self.origin
        a -= np.dot(a, self.normal) * self.normal
        self.u = a / np.linalg.norm(a)
        self.v = np.cross(self.normal, self.u)
        self._shape = _ShPolygon(self.to_plane(P), [self.to_plane(h) for h in self.holes])
        if not self._shape.is_valid:
            self._shape = self._shape.buffer(0)
        shapely.prepare(self._shape)

    def to_plane(self, pts: np.ndarray) -> np.ndarray:
        """(m, 3) object points -> (m, 2) coordinates in the target plane."""
        d = np.asarray(pts, dtype=np.float64).reshape(-1, 3) - self.origin
        return np.column_stack([d @ self.u, d @ self.v])

    @property
    def area(self) -> float:
        """Area (object units squared), holes removed."""
        return float(self._shape.area)

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Ray distances to the target (float64), ``inf`` where a ray misses it.

        Parameters
        ----------
        origins, directions : (m, 3) ndarrays
            Rays in the object frame; distances are in units of ``|direction|``.

        Returns
        -------
        (m,) ndarray
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        denom = d @ self.normal
        num = (self.origin - o) @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / denom
        ok = np.isfinite(t) & (t > 0)
        if not self.two_sided:
            ok &= denom < 0  # ray comes from the front side
        out = np.full(len(o), np.inf)
        if np.any(ok):
            idx = np.nonzero(ok)[0]
            hit = o[idx] + t[idx, None] * d[idx]
            uv = self.to_plane(hit)
            inside = shapely.contains_xy(self._shape, uv[:, 0], uv[:, 1])
            out[idx[inside]] = t[idx[inside]]
        return out


class Scene:
    """Meshes (each with a colour or texture) and an optional target polygon.

    Parameters
    ----------
    objects : iterable of SceneObject or trimesh.Trimesh
        Bare meshes get colours from a palette.
    target : TargetPolygon, optional
    background : (3,) RGB
    """

    def __init__(
        self,
        objects: Iterable[SceneObject | trimesh.Trimesh] = (),
        target: TargetPolygon | None = None,
        background: Sequence[float] = _DEFAULT_BACKGROUND,
    ) -> None:
        objs: list[SceneObject] = []
        for i, o in enumerate(objects):
            if isinstance(o, trimesh.Trimesh):
                o = SceneObject(mesh=o, color=_PALETTE[i % len(_PALETTE)], name=f"mesh{i}")
            elif not isinstance(o, SceneObject):
                raise CameraError("scene objects must be SceneObject or trimesh.Trimesh", kind="bad_render")
            objs.append(o)
        self.objects = objs
        self.target = target
        self.background = _rgb(background, "background")
        self._colors = np.array([_rgb(o.color, "color") for o in objs]).reshape(-1, 3)
        verts, faces, owner = [], [], []
        off = 0
        for i, o in enumerate(objs):
            v = np.asarray(o.mesh.vertices, dtype=np.float64)
            f = np.asarray(o.mesh.faces, dtype=np.int64)
            if len(f) == 0:
                continue
            verts.append(v)
            faces.append(f + off)
            owner.append(np.full(len(f), i, dtype=np.int64))
            off += len(v)
        if faces:
            mesh = trimesh.Trimesh(np.vstack(verts), np.vstack(faces), process=False)
            self._mesh: trimesh.Trimesh | None = mesh
            self._owner = np.concatenate(owner)
            tri = mesh.triangles
            self._p0 = tri[:, 0, :]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            nn = np.linalg.norm(n, axis=1, keepdims=True)
            self._normals = np.divide(n, nn, out=np.zeros_like(n), where=nn > 0)
            self._intersector = _make_intersector(mesh)
        else:
            self._mesh = None
            self._owner = np.zeros(0, dtype=np.int64)
            self._intersector = None

    @property
    def uses_embree(self) -> bool:
        """Whether the embree intersector is in use (else trimesh's numpy fallback)."""
        return self._intersector is not None and "embree" in type(self._intersector).__module__

    def cast_meshes(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First mesh hit of each ray.

        Parameters
        ----------
        origins, directions : (m, 3) ndarrays
            Object frame; ``directions`` need not be unit length.

        Returns
        -------
        t : (m,) ndarray
            Distance along the ray in units of ``|direction|`` (float64), ``inf`` on a miss.
        tri : (m,) int ndarray
            Index of the triangle hit (into the scene's merged mesh), -1 on a miss.
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        t = np.full(len(o), np.inf)
        tri = np.full(len(o), -1, dtype=np.int64)
        if self._intersector is None or len(o) == 0:
            return t, tri
        chunk = 1 << 19
        for s in range(0, len(o), chunk):
            oc, dc = o[s : s + chunk], d[s : s + chunk]
            ti = np.asarray(self._intersector.intersects_first(ray_origins=oc, ray_directions=dc), dtype=np.int64)
            hit = ti >= 0
            if np.any(hit):
                k = ti[hit]
                nrm = self._normals[k]
                denom = np.einsum("ij,ij->i", dc[hit], nrm)
                num = np.einsum("ij,ij->i", self._p0[k] - oc[hit], nrm)
                with np.errstate(divide="ignore", invalid="ignore"):
                    th = num / denom
                good = np.isfinite(th) & (th > 0)
                idx = np.nonzero(hit)[0]
                t[s + idx[good]] = th[good]
                tri[s + idx[good]] = k[good]
        return t, tri

    def shade(
        self, origins: np.ndarray, directions: np.ndarray, ambient: float = 0.25, return_normals: bool = False
    ) -> tuple[np.ndarray, ...]:
        """Colour, label and depth of the first hit of each ray.

        Returns
        -------
        rgb : (m, 3) float ndarray in [0, 255]
        label : (m,) int ndarray
            Object index, :data:`TARGET` or :data:`BACKGROUND`.
        t : (m,) ndarray
            Hit distance in units of ``|direction|`` (``inf`` on a miss).
        normal : (m, 3) ndarray, only with ``return_normals``
            Unit normal of the surface hit (zeros on a miss).
        """
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        t_mesh, tri = self.cast_meshes(o, d)
        t_tgt = self.target.intersect(o, d) if self.target is not None else np.full(len(o), np.inf)
        tgt_first = np.isfinite(t_tgt) & (t_tgt <= t_mesh * (1.0 + 1e-7))
        label = np.full(len(o), BACKGROUND, dtype=np.int64)
        rgb = np.tile(self.background, (len(o), 1))
        mesh_first = (tri >= 0) & ~tgt_first
        dn = d / np.linalg.norm(d, axis=1, keepdims=True)
        if np.any(mesh_first):
            idx = np.nonzero(mesh_first)[0]
            owner = self._owner[tri[idx]]
            label[idx] = owner
            col = self._colors[owner].copy()
            pts = o[idx] + t_mesh[idx, None] * d[idx]
            lit = np.ones(len(idx), dtype=bool)
            for j, ob in enumerate(self.objects):
                sel = owner == j
                if not np.any(sel):
                    continue
                if ob.texture is not None:
                    col[sel] = np.clip(np.asarray(ob.texture(pts[sel]), dtype=np.float64).reshape(-1, 3), 0, 255)
                if not ob.lit:
                    lit[sel] = False
            cosang = np.abs(np.einsum("ij,ij->i", dn[idx], self._normals[tri[idx]]))
            f = np.where(lit, ambient + (1.0 - ambient) * cosang, 1.0)
            rgb[idx] = col * f[:, None]
        if np.any(tgt_first):
            assert self.target is not None  # only a target is hit first
            idx = np.nonzero(tgt_first)[0]
            label[idx] = TARGET
            cosang = np.abs(dn[idx] @ self.target.normal)
            rgb[idx] = _rgb(self.target.color, "target colour") * (ambient + (1.0 - ambient) * cosang)[:, None]
        t = np.where(tgt_first, t_tgt, t_mesh)
        if not return_normals:
            return rgb, label, t
        normal = np.zeros((len(o), 3))
        if np.any(mesh_first):
            normal[mesh_first] = self._normals[tri[mesh_first]]
        if np.any(tgt_first):
            assert self.target is not None
            normal[tgt_first] = self.target.normal
        return rgb, label, t, normal


def scene_for(
    mesh: trimesh.Trimesh | Sequence[trimesh.Trimesh],
    target_polygon: np.ndarray | None = None,
    holes: Sequence[np.ndarray] = (),
    color: Sequence[float] = _PALETTE[0],
    target_color: Sequence[float] = _DEFAULT_TARGET_COLOR,
) -> Scene:
    """A scene of a part (and other meshes) with its target polygon in the target colour,
    e.g. ``scene_for(part.mesh, target.polygon, target.holes)`` for a planner Part/Target."""
    meshes = [mesh] if isinstance(mesh, trimesh.Trimesh) else list(mesh)
    objs = [SceneObject(m, color=color if i == 0 else _PALETTE[i % len(_PALETTE)], name=f"mesh{i}")
            for i, m in enumerate(meshes)]
    tgt = TargetPolygon(target_polygon, holes, color=target_color) if target_polygon is not None else None
    return Scene(objs, target=tgt)


def _make_intersector(mesh: trimesh.Trimesh) -> Any:
    """trimesh's Embree ray intersector for the mesh, or its numpy one without Embree."""
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh)
    except Exception:  # embreex missing or broken: numpy fallback (float64, slower)
        from trimesh.ray.ray_triangle import RayMeshIntersector as _RT

        return _RT(mesh)


def _check_pose(camera2object: np.ndarray) -> np.ndarray:
    T = np.asarray(camera2object, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CameraError("camera2object must be a finite 4 x 4 matrix", kind="bad_pose")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise CameraError("camera2object must be a rigid transform (rotation + translation)", kind="bad_pose")
    return T


def _smooth_field(shape_hw: tuple[int, int], scale_px: float, s: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth random field on the (H*s, W*s) sample grid: white Gaussian noise on a grid of
    spacing ``scale_px`` pixels, bicubically interpolated (unnormalised)."""
    import cv2

    step = max(float(scale_px), 1.0)
    gh = int(math.ceil(shape_hw[0] / step)) + 1
    gw = int(math.ceil(shape_hw[1] / step)) + 1
    g = rng.standard_normal((gh, gw)).astype(np.float32)
    return cv2.resize(g, (shape_hw[1] * s, shape_hw[0] * s), interpolation=cv2.INTER_CUBIC).astype(np.float64).ravel()


def _sample_positions(camera: Camera, s: int) -> np.ndarray:
    """(H*s*W*s, 2) sub-pixel sample positions (px), row-major over the fine grid."""
    fu = (np.arange(camera.width * s) + 0.5) / s - 0.5
    fv = (np.arange(camera.height * s) + 0.5) / s - 0.5
    vv, uu = np.meshgrid(fv, fu, indexing="ij")
    return np.column_stack([uu.ravel(), vv.ravel()])


@dataclass
class RenderLayers:
    """Unaveraged render at ``supersample`` times the camera resolution.

    Attributes
    ----------
    rgb : (H*s, W*s, 3) float ndarray in [0, 255]
    label : (H*s, W*s) int ndarray
        Object index, :data:`TARGET` or :data:`BACKGROUND` per sample.
    depth : (H*s, W*s) ndarray
        Distance along the optical axis (object units), ``inf`` on a miss.
    supersample : int
    normal : (H*s, W*s, 3) ndarray
        Unit normal of the surface hit (object frame; zeros on a miss).
    """

    rgb: np.ndarray
    label: np.ndarray
    depth: np.ndarray
    supersample: int
    normal: np.ndarray | None = None

    def edges(self, depth_jump: float = 0.02, crease_deg: float = 25.0) -> np.ndarray:
        """(H*s, W*s) bool: samples next to a silhouette, a depth jump (relative
        ``depth_jump``), a crease (normals ``crease_deg`` apart) or a change of object."""
        lab, d = self.label, self.depth
        e = np.zeros(lab.shape, dtype=bool)
        cos_c = math.cos(math.radians(crease_deg))
        for axis in (0, 1):
            sl_a = [slice(None), slice(None)]
            sl_b = [slice(None), slice(None)]
            sl_a[axis] = slice(None, -1)
            sl_b[axis] = slice(1, None)
            a, b = tuple(sl_a), tuple(sl_b)
            diff = lab[a] != lab[b]
            da, db = d[a], d[b]
            fin = np.isfinite(da) & np.isfinite(db)
            with np.errstate(invalid="ignore"):
                jump = fin & (np.abs(da - db) > depth_jump * np.minimum(da, db))
            diff |= jump
            if self.normal is not None:
                dot = np.einsum("ijk,ijk->ij", self.normal[a], self.normal[b])
                diff |= fin & (dot < cos_c)
            e[a] |= diff
            e[b] |= diff
        return e

    def target_area_px(self) -> float:
        """Image area (camera pixels) where the target is the first hit."""
        return float(np.count_nonzero(self.label == TARGET)) / self.supersample**2


def _as_scene(scene: Scene | Iterable[SceneObject | trimesh.Trimesh] | trimesh.Trimesh) -> Scene:
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, (trimesh.Trimesh, SceneObject)):
        return Scene([scene])
    return Scene(list(scene))


def render_layers(
    camera: Camera,
    camera2object: np.ndarray,
    scene: Scene | Iterable[SceneObject | trimesh.Trimesh] | trimesh.Trimesh,
    supersample: int = 1,
    warp_px: float = 0.0,
    warp_scale_px: float = 12.0,
    ambient: float = 0.25,
    rng: np.random.Generator | int | None = None,
) -> RenderLayers:
    """Ray-cast the scene at ``supersample`` x the camera resolution.

    Parameters
    ----------
    camera : Camera
    camera2object : (4, 4) ndarray
        Camera pose in the object frame (OpenCV camera axes).
    scene : Scene, or meshes / SceneObjects
    supersample : int
        Samples per pixel along each axis (s x s per pixel, on a regular sub-grid).
    warp_px : float
        RMS length (px) of a smooth random displacement of the sample positions: each
        component is a bicubically interpolated grid of Gaussian noise with spacing
        ``warp_scale_px`` (px), normalised so that ``sqrt(<dx^2 + dy^2>) = warp_px`` over
        the image. It moves image features by about ``warp_px`` in random directions (a
        geometric pixel noise); 0 disables it.
    warp_scale_px : float
        Correlation length (px) of the warp field.
    ambient : float
        Ambient fraction of the Lambertian headlight shading, in [0, 1].
    rng : numpy Generator or seed, optional
        Randomness of the warp.

    Returns
    -------
    RenderLayers
    """
    T = _check_pose(camera2object)
    s = int(supersample)
    if s < 1 or s > 16:
        raise CameraError("supersample must be an integer in 1..16", kind="bad_render")
    if not (0.0 <= ambient <= 1.0):
        raise CameraError("ambient must be in [0, 1]", kind="bad_render")
    sc = _as_scene(scene)
    uv = _sample_positions(camera, s)
    if warp_px > 0:
        gen = np.random.default_rng(rng)
        dx = _smooth_field((camera.height, camera.width), warp_scale_px, s, gen)
        dy = _smooth_field((camera.height, camera.width), warp_scale_px, s, gen)
        rms = math.sqrt(float(np.mean(dx * dx + dy * dy)))
        if rms > 0:
            uv = uv + np.column_stack([dx, dy]) * (warp_px / rms)
    dirs_cam = camera.pixel_rays(uv)
    dirs = dirs_cam @ T[:3, :3].T
    origins = np.broadcast_to(T[:3, 3], dirs.shape)
    rgb, label, t, normal = sc.shade(origins, dirs, ambient=ambient, return_normals=True)
    H, W = camera.height * s, camera.width * s
    depth = t * dirs_cam[:, 2]
    return RenderLayers(rgb.reshape(H, W, 3), label.reshape(H, W), depth.reshape(H, W), s, normal.reshape(H, W, 3))


def _defocus_sigma_px(camera: Camera, depth: np.ndarray, unit_mm: float) -> np.ndarray:
    """Gaussian sigma (px) equivalent to the thin-lens blur disc at each depth (scene units)."""
    f, N, s = camera.focal_length_mm, camera.f_number, camera.focus_distance_mm
    d = np.where(np.isfinite(depth), depth * unit_mm, 1e12)
    d = np.maximum(d, f * 1.0001)
    v_s = 1.0 / (1.0 / f - 1.0 / s)
    v_d = 1.0 / (1.0 / f - 1.0 / d)
    blur_mm = (f / N) * np.abs(v_d - v_s) / v_d  # blur disc diameter on the sensor
    # a uniform disc of diameter c has a standard deviation c / (2 sqrt 2) along each axis
    return blur_mm / float(np.mean(camera.pixel_size_mm)) / (2.0 * math.sqrt(2.0))


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    import cv2

    if sigma <= 0:
        return img
    return cv2.GaussianBlur(img.astype(np.float32), (0, 0), float(sigma), borderType=cv2.BORDER_REPLICATE).astype(np.float64)


def render(
    camera: Camera,
    camera2object: np.ndarray,
    scene: Scene | Iterable[SceneObject | trimesh.Trimesh] | trimesh.Trimesh,
    supersample: int = 2,
    noise_sigma: float = 0.0,
    warp_px: float = 0.0,
    warp_scale_px: float = 12.0,
    psf_sigma_px: float = 0.0,
    defocus_unit_mm: float | None = None,
    ambient: float = 0.25,
    edges: bool = True,
    depth_cue: float = 0.35,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """Render what the camera sees: an ``(H, W, 3)`` uint8 RGB image.

    Shading, for a person to read the scene: Lambertian with a headlight (``ambient`` plus
    ``(1 - ambient) |cos|`` of the angle between the ray and the surface normal), darkened
    with distance by up to ``depth_cue`` (linearly from the nearest to the farthest surface
    in view, so a floor seen through a hole is darker than the plate around the hole), and,
    with ``edges``, dark outlines at silhouettes, depth jumps and creases
    (:meth:`RenderLayers.edges`). Turn both off (``edges=False, depth_cue=0``) for images
    that are measured, e.g. calibration images.

    Each pixel is the mean of ``supersample**2`` ray samples (box filter). Then, in this
    order: a Gaussian optical blur of ``psf_sigma_px`` pixels (the lens' point-spread
    function; a sharp step edge otherwise "pixel-locks" sub-pixel corner detectors); when
    ``defocus_unit_mm`` is given (the length of one scene unit in mm), the depth-dependent
    defocus blur of the thin lens (the blur disc at each pixel's depth for the camera's
    f-number and focus distance, as a Gaussian of the same variance; the seed's view B,
    "visible but out of focus"); Gaussian pixel noise of standard deviation ``noise_sigma``
    grey levels per channel; rounding and clipping to [0, 255]. See :func:`render_layers`
    for the other parameters.
    """
    gen = np.random.default_rng(rng)
    lay = render_layers(camera, camera2object, scene, supersample=supersample, warp_px=warp_px,
                        warp_scale_px=warp_scale_px, ambient=ambient, rng=gen)
    s = lay.supersample
    H, W = camera.height, camera.width
    rgb = lay.rgb
    if depth_cue > 0:
        fin = np.isfinite(lay.depth)
        if np.any(fin):
            dmin, dmax = float(lay.depth[fin].min()), float(lay.depth[fin].max())
            if dmax > dmin:
                k = np.where(fin, (lay.depth - dmin) / (dmax - dmin), 0.0)
                rgb = rgb * (1.0 - float(depth_cue) * k)[..., None]
    if edges:
        e = lay.edges()
        if s > 1:  # outline about one pixel wide
            import cv2

            e = cv2.dilate(e.astype(np.uint8), np.ones((max(1, s // 2), max(1, s // 2)), np.uint8)).astype(bool)
        rgb = np.where(e[..., None], rgb * 0.35, rgb)
    img = rgb.reshape(H, s, W, s, 3).mean(axis=(1, 3))
    img = _blur(img, psf_sigma_px)
    if defocus_unit_mm is not None:
        depth = np.median(lay.depth.reshape(H, s, W, s).transpose(0, 2, 1, 3).reshape(H, W, s * s), axis=2)
        sig = _defocus_sigma_px(camera, depth, float(defocus_unit_mm))
        levels = [0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0]
        stack = [img] + [_blur(img, lv) for lv in levels[1:]]
        sig = np.clip(sig, 0.0, levels[-1])
        k = np.clip(np.searchsorted(levels, sig, side="right") - 1, 0, len(levels) - 2)
        lo = np.asarray(levels)[k]
        hi = np.asarray(levels)[k + 1]
        w = ((sig - lo) / (hi - lo))[..., None]
        st = np.stack(stack)  # (L, H, W, 3)
        rows, cols = np.indices((H, W))
        img = (1 - w) * st[k, rows, cols] + w * st[k + 1, rows, cols]
    if noise_sigma > 0:
        img = img + gen.normal(0.0, float(noise_sigma), img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an ``(H, W, 3)`` RGB (or ``(H, W)`` grey) uint8 image (cv2.imencode)."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise CameraError("encode_png needs an (H, W) or (H, W, 3) uint8 image", kind="bad_render")
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - cv2 failure
        raise CameraError("PNG encoding failed", kind="bad_render")
    return buf.tobytes()


def render_png(
    camera: Camera,
    camera2object: np.ndarray,
    scene: Scene | Iterable[SceneObject | trimesh.Trimesh] | trimesh.Trimesh,
    **kwargs: Any,
) -> bytes:
    """:func:`render` then :func:`encode_png`: PNG bytes at the camera's resolution."""
    return encode_png(render(camera, camera2object, scene, **kwargs))


@dataclass
class SeenFraction:
    """Result of :func:`measure_seen`.

    Attributes
    ----------
    fraction : float
        ``seen_samples / target_samples``; 0.0 when the target is nowhere in the image.
    seen_samples : int
        Samples whose first hit is the target.
    target_samples : int
        Samples where the target alone would be hit (inside the image).
    sample_spacing_px : float
        Spacing of the sampling grid, in camera pixels.
    target_area_px : float
        ``target_samples * spacing**2``: the target's unoccluded image area (px^2).
    """

    fraction: float
    seen_samples: int
    target_samples: int
    sample_spacing_px: float
    target_area_px: float


def measure_seen(
    camera: Camera,
    camera2object: np.ndarray,
    occluder_mesh: trimesh.Trimesh | Sequence[trimesh.Trimesh] | None,
    target_polygon: np.ndarray,
    holes: Sequence[np.ndarray] = (),
    min_samples: int = 250_000,
    max_samples: int = 4_000_000,
) -> SeenFraction:
    """How much of the target's image is unoccluded, sampled finer than the pixels.

    The target's image (within the camera's image rectangle) is sampled on a jittered
    (stratified) grid, one random sample per cell from a fixed-seed generator, with at least
    ``min_samples`` samples on the target (cells at most one pixel, at most ``max_samples``
    rays in all). Jitter keeps edges that are aligned with the grid from biasing the count:
    the error is random, about ``sqrt(boundary cells) / 2`` samples. A sample counts as *target* when its ray meets the target
    polygon (front side, inside the outer loop and outside the holes) and as *seen* when,
    in addition, no occluder triangle is hit closer (relative tolerance 1e-7 along the
    ray, so an occluder face coplanar with the target does not hide it).

    Parameters
    ----------
    camera : Camera
    camera2object : (4, 4) ndarray
    occluder_mesh : trimesh.Trimesh, list of them, or None
        Everything that may hide the target (may include the face the target lies on).
    target_polygon : (n, 3) ndarray
        Outer loop, counter-clockwise seen from the front (object frame).
    holes : sequence of (k, 3) ndarrays

    Returns
    -------
    SeenFraction
    """
    T = _check_pose(camera2object)
    tgt = TargetPolygon(target_polygon, holes)
    if occluder_mesh is None:
        meshes: list[trimesh.Trimesh] = []
    elif isinstance(occluder_mesh, trimesh.Trimesh):
        meshes = [occluder_mesh]
    else:
        meshes = list(occluder_mesh)
    scene = Scene(meshes)
    eye = T[:3, 3]
    if np.dot(eye - tgt.origin, tgt.normal) <= 0:
        return SeenFraction(0.0, 0, 0, 1.0, 0.0)
    # image-space extent of the target: dense samples of its boundary
    loops = [tgt.polygon] + list(tgt.holes)
    samples = []
    for L in loops:
        Q = np.roll(L, -1, axis=0)
        w = np.linspace(0.0, 1.0, 65)[:-1]
        samples.append((L[:, None, :] * (1 - w)[None, :, None] + Q[:, None, :] * w[None, :, None]).reshape(-1, 3))
    pts = np.vstack(samples)
    pc = (pts - eye) @ T[:3, :3]
    lo_img = np.array([-0.5, -0.5])
    hi_img = np.array([camera.width - 0.5, camera.height - 0.5])
    if np.all(pc[:, 2] > 1e-12 * np.linalg.norm(pc, axis=1).max()):
        uv = camera.project(pc)
        lo = np.maximum(np.min(uv, axis=0) - 1.0, lo_img)
        hi = np.minimum(np.max(uv, axis=0) + 1.0, hi_img)
        poly_uv = uv[: 64 * len(tgt.polygon)]
        x, y = poly_uv[:, 0], poly_uv[:, 1]
        area_est = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    else:  # target crosses the camera plane: sample the whole image
        lo, hi = lo_img, hi_img
        area_est = float(np.prod(hi - lo))
    if np.any(hi <= lo):
        return SeenFraction(0.0, 0, 0, 1.0, 0.0)
    box = float(np.prod(hi - lo))
    area_est = min(max(area_est, 1e-6), box)
    h = min(1.0, math.sqrt(area_est / float(min_samples)))
    if box / (h * h) > max_samples:
        h = math.sqrt(box / float(max_samples))
    nu = max(1, int(math.ceil((hi[0] - lo[0]) / h)))
    nv = max(1, int(math.ceil((hi[1] - lo[1]) / h)))
    su = lo[0] + (np.arange(nu) + 0.5) * ((hi[0] - lo[0]) / nu)
    sv = lo[1] + (np.arange(nv) + 0.5) * ((hi[1] - lo[1]) / nv)
    spacing = math.sqrt(((hi[0] - lo[0]) / nu) * ((hi[1] - lo[1]) / nv))
    n_tgt = 0
    n_seen = 0
    cu, cv = (hi[0] - lo[0]) / nu, (hi[1] - lo[1]) / nv
    jitter = np.random.default_rng(0)  # fixed seed: the same inputs give the same fraction
    rows_per_chunk = max(1, (1 << 19) // nu)
    for r0 in range(0, nv, rows_per_chunk):
        vv, uu = np.meshgrid(sv[r0 : r0 + rows_per_chunk], su, indexing="ij")
        uvs = np.column_stack([uu.ravel(), vv.ravel()])
        uvs += (jitter.random(uvs.shape) - 0.5) * np.array([cu, cv])
        dirs = camera.pixel_rays(uvs) @ T[:3, :3].T
        origins = np.broadcast_to(eye, dirs.shape)
        t_t = tgt.intersect(origins, dirs)
        hit = np.isfinite(t_t)
        if not np.any(hit):
            continue
        n_tgt += int(np.count_nonzero(hit))
        t_m, _ = scene.cast_meshes(origins[hit], dirs[hit])
        n_seen += int(np.count_nonzero(t_t[hit] <= t_m * (1.0 + 1e-7)))
    frac = (n_seen / n_tgt) if n_tgt else 0.0
    return SeenFraction(float(frac), n_seen, n_tgt, float(spacing), float(n_tgt * spacing * spacing))


def seen_fraction(
    camera: Camera,
    camera2object: np.ndarray,
    occluder_mesh: trimesh.Trimesh | Sequence[trimesh.Trimesh] | None,
    target_polygon: np.ndarray,
    holes: Sequence[np.ndarray] = (),
) -> float:
    """Fraction of the target's image that is seen: (samples whose first hit is the target)
    / (samples where the target alone would be hit), within the image.

    1.0 from inside the viewing region, below 1.0 when something hides part of the target;
    0.0 when no part of the target's front is in the image. Sampling is at least 250 000
    rays on the target (stratified sub-pixel samples), so the fraction is exact to about
    1e-4 whatever the target's image size. See :func:`measure_seen` for the details and counts.

    Parameters
    ----------
    camera : Camera
    camera2object : (4, 4) ndarray
    occluder_mesh : trimesh.Trimesh, list of them, or None
    target_polygon : (n, 3) ndarray
        Counter-clockwise seen from the front (object frame).
    holes : sequence of (k, 3) ndarrays

    Returns
    -------
    float in [0, 1]
    """
    return measure_seen(camera, camera2object, occluder_mesh, target_polygon, holes).fraction


def checkerboard_texture(
    board2object: np.ndarray,
    square: float,
    dark: Sequence[float] = (20, 20, 20),
    light: Sequence[float] = (235, 235, 235),
) -> Texture:
    """A chessboard texture on the plane ``z = 0`` of the board frame.

    The square with corner ``(i*square, j*square)`` (board frame x, y) is dark when
    ``i + j`` is even. Inner corners are therefore at ``(i*square, j*square, 0)`` for integer
    i, j, the object points OpenCV's chessboard detection reports.

    Parameters
    ----------
    board2object : (4, 4) ndarray
        Pose of the board frame in the object (scene) frame.
    square : float
        Square size (object units).

    Returns
    -------
    callable
        ``(m, 3)`` object points -> ``(m, 3)`` RGB.
    """
    T = np.asarray(board2object, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    dk, lt = _rgb(dark, "dark"), _rgb(light, "light")

    def tex(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3) - t
        bx = p @ R[:, 0]
        by = p @ R[:, 1]
        parity = (np.floor(bx / square).astype(np.int64) + np.floor(by / square).astype(np.int64)) & 1
        out = np.empty((len(p), 3))
        out[:] = lt
        out[parity == 0] = dk
        return out

    return tex


def checkerboard_object(
    board2object: np.ndarray,
    inner_corners: tuple[int, int],
    square: float,
    margin: float | None = None,
    name: str = "checkerboard",
) -> SceneObject:
    """A flat chessboard calibration target as a textured, unlit rectangle.

    Parameters
    ----------
    board2object : (4, 4) ndarray
        Pose of the board frame (corners in its z = 0 plane) in the object frame.
    inner_corners : (cols, rows)
        Inner corners along board x and y (OpenCV's ``patternSize``); the board has
        ``cols + 1`` x ``rows + 1`` squares, its first inner corner at the board origin.
    square : float
        Square size (object units).
    margin : float, optional
        White border around the squares (default one square).

    Returns
    -------
    SceneObject
        Its mesh is the board rectangle (2 triangles) in the object frame.
    """
    cols, rows = int(inner_corners[0]), int(inner_corners[1])
    m = square if margin is None else float(margin)
    x0, x1 = -square - m, cols * square + m
    y0, y1 = -square - m, rows * square + m
    T = np.asarray(board2object, dtype=np.float64)
    vb = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    v = vb @ T[:3, :3].T + T[:3, 3]
    mesh = trimesh.Trimesh(v, np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    base = checkerboard_texture(T, square)
    lt = np.array([235.0, 235.0, 235.0])
    R, t = T[:3, :3], T[:3, 3]

    def tex(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        col = base(p)
        q = p - t
        bx = q @ R[:, 0]
        by = q @ R[:, 1]
        border = (bx < -square) | (bx > cols * square) | (by < -square) | (by > rows * square)
        col[border] = lt
        return col

    return SceneObject(mesh=mesh, color=(235, 235, 235), texture=tex, lit=False, name=name)
