"""A simulated work cell: the CRR with its hand-eye camera and a part on the table.

It runs the seed's procedure in simulation with a *true* cell (the part's pose in the world,
the camera's mount on the gripper) that the procedure does not see:

1. :meth:`SimulatedCell.calibrate` — hand-eye calibration from rendered chessboard images
   (:func:`robot_adapter.calibration.simulate_calibration`), giving the estimated
   ``camera2gripper``;
2. :meth:`SimulatedCell.localize` — one image of the part's top-face features (dark circles,
   as on the seed's part), blob centres, PnP, equation 4: the estimated ``object2world``;
3. :meth:`SimulatedCell.run_view` — for a planned ``camera2object`` (part units), the
   gripper pose by equation 3 from the *estimates*, the free roll searched for a reachable
   pose, a joint program executed on the simulated CRR, then the image rendered from the
   pose *actually reached* (true transforms) and the seen fraction of the target measured.

The part and the planner work in the part's units (``units_to_m`` metres each, 1e-3 for
millimetres); the robot side in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import trimesh

from planner.camera import Camera, look_at
from planner.render import Scene, SceneObject, TargetPolygon, measure_seen, render
from robot_adapter.backend import SimulatedCRR
from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER, CalibrationRun, simulate_calibration
from robot_adapter.description import RobotDescription, load_robot
from robot_adapter.errors import LocalizationError
from robot_adapter.kinematics import Kinematics
from robot_adapter.localization import LocalizationResult, associate, detect_blobs, localize_object
from robot_adapter.trajectory import JointTrajectory, ViewTarget, view_program
from robot_adapter.transforms import (
    check_transform,
    invert,
    make_transform,
    rot_z,
    rotation_from_rpy,
    scale_translation,
    transform_distance,
    transform_points,
)

__all__ = ["ViewOutcome", "SimulatedCell", "top_face_features"]


def top_face_features(mesh: trimesh.Trimesh, count: int = 6, radius: float = 3.0,
                      clearance: float = 2.0) -> np.ndarray:
    """Centres (part units) for ``count`` circular marks on the part's highest upward face
    level, each a full circle of ``radius`` on material (not over a hole), spread out.

    Returns
    -------
    (count, 3) ndarray
    """
    nrm = mesh.face_normals
    up = nrm[:, 2] > 1 - 1e-9
    ztop = float(mesh.triangles_center[up, 2].max())
    tri = mesh.triangles[up & (np.abs(mesh.triangles_center[:, 2] - ztop) < 1e-6)]
    lo, hi = tri[:, :, :2].reshape(-1, 2).min(axis=0), tri[:, :, :2].reshape(-1, 2).max(axis=0)
    from shapely.geometry import Point, Polygon
    from shapely.ops import unary_union

    top = unary_union([Polygon(t[:, :2]) for t in tri]).buffer(0)
    gx = np.linspace(lo[0], hi[0], 41)
    gy = np.linspace(lo[1], hi[1], 41)
    cand = [(x, y) for x in gx for y in gy if top.contains(Point(x, y).buffer(radius + clearance))]
    if len(cand) < count:
        raise LocalizationError("the part's top face has no room for the feature marks")
    cand = np.array(cand)
    chosen = [int(np.argmin(cand @ [1.0, 1.0]))]  # farthest-point sampling from a corner
    d = np.linalg.norm(cand - cand[chosen[0]], axis=1)
    while len(chosen) < count:
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(cand - cand[k], axis=1))
    return np.column_stack([cand[chosen], np.full(count, ztop)])


@dataclass
class ViewOutcome:
    """One executed view.

    Attributes
    ----------
    name, kind : str
    planned_camera2object : (4, 4)
        As planned (part units).
    reached_camera2object : (4, 4)
        Where the camera actually was relative to the part (true transforms, part units).
    commanded_camera2object : (4, 4)
        The planned pose turned by the chosen roll about the optical axis.
    camera_roll : float
        Roll (rad) about the optical axis chosen for reachability.
    position_error : float
        Distance (part units) between the planned and the reached camera centre.
    axis_error_deg : float
        Angle between the planned and the reached optical axes.
    seen_fraction : float
        Of the target, in the image from the reached pose.
    program : JointTrajectory
    final_joints : (n_joints,) ndarray
    image : (H, W, 3) uint8 or None
    """

    name: str
    kind: str
    planned_camera2object: np.ndarray
    reached_camera2object: np.ndarray
    commanded_camera2object: np.ndarray
    camera_roll: float
    position_error: float
    axis_error_deg: float
    seen_fraction: float
    program: JointTrajectory
    final_joints: np.ndarray
    image: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "seen_fraction": self.seen_fraction,
            "planned_position": self.planned_camera2object[:3, 3].tolist(),
            "reached_position": self.reached_camera2object[:3, 3].tolist(),
            "position_error": self.position_error,
            "axis_error_deg": self.axis_error_deg,
            "camera_roll": self.camera_roll,
            "planned_camera2object": self.planned_camera2object.tolist(),
            "reached_camera2object": self.reached_camera2object.tolist(),
            "final_joint_positions": [float(v) for v in self.final_joints],
            "joint_names": list(self.program.joint_names),
            "program_duration": self.program.duration,
        }


class SimulatedCell:
    """The simulated cell (see the module docstring).

    Parameters
    ----------
    part_mesh : trimesh.Trimesh
        The part, in its own units.
    target_polygon : (n, 3), holes : sequence of (k, 3)
        The target (part units).
    units_to_m : float
        Metres per part unit.
    object2world : (4, 4), optional
        True pose of the part in the world (metres); default: on the table at
        (0.5, 0.35, 0) m, turned 20 deg about z.
    camera2gripper : (4, 4)
        True camera mount.
    nominal_object2world : (4, 4), optional
        Where the part is expected to be (the localization's prior and feature
        association); default the truth moved by (3, -2, 0) mm and turned 1.5 deg.
    camera : Camera
    robot : RobotDescription
    joint_noise : float
        Positioning noise of the simulated robot (m, rad per joint, at waypoints).
    features : (m, 3), optional
        Feature-mark centres on the part (part units); default :func:`top_face_features`.
    feature_radius : float
        Radius of the marks (part units).
    rng : seed
    """

    def __init__(
        self,
        part_mesh: trimesh.Trimesh,
        target_polygon: np.ndarray,
        holes: Sequence[np.ndarray] = (),
        units_to_m: float = 1e-3,
        object2world: np.ndarray | None = None,
        camera2gripper: np.ndarray = DEFAULT_CAMERA2GRIPPER,
        nominal_object2world: np.ndarray | None = None,
        camera: Camera | None = None,
        robot: RobotDescription | None = None,
        joint_noise: float = 0.0,
        features: np.ndarray | None = None,
        feature_radius: float = 3.0,
        rng: int | None = 0,
    ) -> None:
        self.mesh = part_mesh
        self.target_polygon = np.asarray(target_polygon, dtype=np.float64)
        self.holes = [np.asarray(h, dtype=np.float64) for h in holes]
        self.units_to_m = float(units_to_m)
        self.true_object2world = check_transform(
            object2world if object2world is not None else make_transform(rot_z(math.radians(20.0)), [0.5, 0.35, 0.0]),
            "object2world")
        self.true_camera2gripper = check_transform(camera2gripper, "camera2gripper")
        self.nominal_object2world = (check_transform(nominal_object2world, "nominal_object2world")
                                     if nominal_object2world is not None else
                                     self.true_object2world @ make_transform(rotation_from_rpy(0.0, 0.0, math.radians(1.5)),
                                                                             [0.003, -0.002, 0.0]))
        self.camera = camera if camera is not None else Camera.javelin()
        self.robot = robot if robot is not None else load_robot("crr")
        self.kin = Kinematics(self.robot)
        self.rng = np.random.default_rng(rng)
        self.sim = SimulatedCRR(self.robot, camera2gripper=self.true_camera2gripper, joint_noise=joint_noise, rng=self.rng)
        self.features = top_face_features(part_mesh, radius=feature_radius) if features is None else np.asarray(features, float)
        self.feature_radius = float(feature_radius)
        self.camera2gripper: np.ndarray | None = None  # estimates
        self.object2world: np.ndarray | None = None
        self.calibration: CalibrationRun | None = None
        self.localization: LocalizationResult | None = None
        self._scene = self._make_scene()

    # ------------------------------------------------------------------ scene
    def _make_scene(self) -> Scene:
        feats = self.features
        r = self.feature_radius
        ztop = float(feats[:, 2].max()) if len(feats) else math.inf

        def tex(p: np.ndarray) -> np.ndarray:
            out = np.tile([172.0, 178.0, 188.0], (len(p), 1))
            on_top = np.abs(p[:, 2] - ztop) < 1e-6 * max(1.0, abs(ztop))
            if np.any(on_top) and len(feats):
                d = np.min(np.linalg.norm(p[on_top, None, :2] - feats[None, :, :2], axis=2), axis=1)
                idx = np.nonzero(on_top)[0][d < r]
                out[idx] = [25.0, 25.0, 30.0]
            return out

        return Scene([SceneObject(self.mesh, texture=tex, name="part")],
                     target=TargetPolygon(self.target_polygon, self.holes))

    def _part2world(self, object2world: np.ndarray) -> np.ndarray:
        """``part2world`` with the part's units: scale then place."""
        S = np.diag([self.units_to_m] * 3 + [1.0])
        return object2world @ S

    def camera2object_from_world(self, camera2world: np.ndarray, object2world: np.ndarray) -> np.ndarray:
        """Camera pose relative to the part, in part units."""
        return scale_translation(invert(object2world) @ camera2world, 1.0 / self.units_to_m)

    def image_from(self, camera2world: np.ndarray, **kw: Any) -> np.ndarray:
        """Render what the camera sees from a (true) world pose (metres)."""
        c2o = self.camera2object_from_world(camera2world, self.true_object2world)
        kw.setdefault("supersample", 2)
        kw.setdefault("defocus_unit_mm", self.units_to_m * 1000.0)
        return render(self.camera, c2o, self._scene, rng=self.rng, **kw)

    # ------------------------------------------------------------------ steps
    def calibrate(self, **kwargs: Any) -> CalibrationRun:
        """Simulated hand-eye calibration; sets the estimated ``camera2gripper``.

        Keyword arguments go to :func:`simulate_calibration` (default 12 poses, 0.3 px).
        The robot ends at home afterwards, and the run's own simulated robot is separate.
        """
        kwargs.setdefault("rng", self.rng)
        run = simulate_calibration(self.robot, self.camera, self.true_camera2gripper, **kwargs)
        self.calibration = run
        self.camera2gripper = run.result.camera2gripper
        return run

    def localize(self, standoff: float = 0.42, tilt_deg: float = 15.0, noise_sigma: float = 2.0) -> LocalizationResult:
        """Locate the part from one image of its feature marks (equation 4).

        The robot moves the camera above the part's *nominal* position (``standoff`` metres
        from the marks' centre, ``tilt_deg`` from vertical), an image is rendered from the
        pose reached, the marks' blob centres are matched to their positions predicted from
        the nominal pose, and PnP + equation 4 with the *estimated* ``camera2gripper`` give
        ``object2world``.
        """
        if self.camera2gripper is None:
            raise LocalizationError("calibrate the camera first (camera2gripper unknown)")
        P2W_nom = self._part2world(self.nominal_object2world)
        centre_w = transform_points(P2W_nom, self.features.mean(axis=0))
        t = math.radians(tilt_deg)
        eye = centre_w + standoff * np.array([math.sin(t), -0.3 * math.sin(t), math.cos(t)])
        c2w = look_at(eye, centre_w, up_hint=np.array([0.0, 1.0, 0.0]))
        # the view is planned in the world: express it relative to the nominal part (metres)
        sol = self.kin.solve_view(invert(self.nominal_object2world) @ c2w, self.nominal_object2world,
                                  self.camera2gripper, roll_samples=72, seed=self.sim.joint_state())
        prog = view_program(self.kin, self.sim.joint_state(), [ViewTarget("localize", sol.joints)],
                            self.camera2gripper, approach_distance=0.0)
        rep = self.sim.execute(prog)
        reached = rep.view("localize")
        img = self.image_from(reached.camera2world, supersample=3, psf_sigma_px=0.8, noise_sigma=noise_sigma,
                              edges=False, depth_cue=0.0, defocus_unit_mm=None)
        blobs = detect_blobs(img, dark=True)
        feats_m = self.features * self.units_to_m
        # prediction from what the procedure knows: the reported gripper pose, the estimated
        # hand-eye transform and the nominal part pose
        c2w_est = reached.gripper2world @ self.camera2gripper
        predicted = self.camera.project_from(invert(self.nominal_object2world) @ c2w_est, feats_m)
        match = associate(blobs, predicted, max_distance_px=25.0)
        ok = match >= 0
        if ok.sum() < 4:
            raise LocalizationError(f"only {int(ok.sum())} of {len(match)} feature marks found in the image")
        res = localize_object(self.camera, feats_m[ok], blobs[match[ok]], reached.gripper2world, self.camera2gripper,
                              visible_normal=np.array([0.0, 0.0, 1.0]), prior_object2world=self.nominal_object2world)
        self.localization = res
        self.object2world = res.object2world
        return res

    def run_view(self, name: str, camera2object: np.ndarray, kind: str = "view", keep_image: bool = True,
                 roll_samples: int = 360) -> ViewOutcome:
        """Place the camera at a planned view and measure what it sees.

        Parameters
        ----------
        name, kind : str
        camera2object : (4, 4)
            Planned camera pose relative to the part, part units (optical axis through the
            target centre; its roll is free).

        Returns
        -------
        ViewOutcome
        """
        if self.camera2gripper is None or self.object2world is None:
            raise LocalizationError("calibrate and localize before placing the camera")
        planned = check_transform(camera2object, "camera2object")
        c2o_m = scale_translation(planned, self.units_to_m)
        sol = self.kin.solve_view(c2o_m, self.object2world, self.camera2gripper, roll_samples=roll_samples,
                                  seed=self.sim.joint_state())
        prog = view_program(self.kin, self.sim.joint_state(), [ViewTarget(name, sol.joints)], self.camera2gripper)
        rep = self.sim.execute(prog)
        c2w_true = rep.view(name).camera2world
        reached = self.camera2object_from_world(c2w_true, self.true_object2world)
        m = measure_seen(self.camera, reached, self.mesh, self.target_polygon, self.holes)
        img = self.image_from(c2w_true) if keep_image else None
        pos_err = float(np.linalg.norm(reached[:3, 3] - planned[:3, 3]))
        ax = float(np.clip(reached[:3, 2] @ planned[:3, 2], -1.0, 1.0))
        return ViewOutcome(name, kind, planned, reached, scale_translation(sol.camera2object, 1.0 / self.units_to_m),
                           sol.camera_roll, pos_err, math.degrees(math.acos(ax)), m.fraction, prog, rep.final_joints, img)

    def errors(self) -> dict[str, Any]:
        """Calibration and localization errors against the simulation's truth."""
        out: dict[str, Any] = {}
        if self.calibration is not None:
            dt, dr = transform_distance(self.camera2gripper, self.true_camera2gripper)
            out["calibration"] = {"rotation_error_deg": math.degrees(dr), "translation_error": dt,
                                  "translation_unit": "m", "corner_rms_px": self.calibration.corner_rms_px,
                                  "poses_used": self.calibration.poses_used}
        if self.object2world is not None:
            dt, dr = transform_distance(self.object2world, self.true_object2world)
            out["localization"] = {"rotation_error_deg": math.degrees(dr), "translation_error": dt,
                                   "translation_unit": "m", "rms_px": self.localization.rms_px,
                                   "chosen_by": self.localization.chosen_by}
        return out
