"""The seed's camera-placement experiment, end to end in simulation (issue 6 item 6).

:func:`run_experiment`:

1. plans the Figure-9 scene (:func:`planner.scenes.figure9`, :func:`planner.plan_visibility`)
   and its viewpoints (:func:`planner.viewpoints.plan_viewpoints`);
2. names them as in the seed: **A** the comfortable view through the small hole, **B** the
   comfortable view through the large hole, **C** and **D** the corresponding critical views
   (the hole a component is seen through is the one its sight line to the target centre
   crosses at the top plate);
3. in a :class:`robot_adapter.simulation.SimulatedCell`: hand-eye calibration from rendered
   chessboard images, localization of the part from its top-face marks (equation 4), then
   per view the gripper pose by equation 3 from the *estimated* ``camera2gripper`` and
   ``object2world``, a joint program executed on the simulated CRR, and the image rendered
   from the pose actually reached (the simulation's *true* transforms, so calibration and
   localization errors show);
4. writes ``A.png`` ... ``D.png`` and ``report.json`` atomically.

Decisions (documented)
----------------------
* **Seen fraction.** Measured with :func:`planner.render.measure_seen` against the part's
  triangles that are not entirely in the closed half-space behind the target's plane
  (:func:`front_occluders`). This culling is exact: a triangle with every vertex on or behind
  the target plane cannot lie between a camera in front of the plane and a target point. It
  removes a float32 grazing artefact of the ray caster: a ray that meets the target within
  ~1e-5 mm of its edge can hit the cube's own side face (which shares that edge) a few 1e-6
  mm "in front" of the target, more than ``measure_seen``'s 1e-7 relative tolerance, and one
  such sample in ~250 000 made a fully visible target read 0.999996. The fraction against
  the whole mesh is reported too (``seen_fraction_full_mesh``).
* **Localization check.** The procedure sees the PnP reprojection RMS of its localization;
  above :data:`LOCALIZATION_MAX_RMS_PX` a feature centre is taken as wrong and the part is
  localized again from another view (:data:`LOCALIZATION_TILTS_DEG`, up to
  ``localization_attempts``). Every attempt is reported. (Seen with seed 3: one mark's blob
  centre is 3.5 px off, RMS 0.88 px, the part 1.5 deg / 4.5 mm off; a new image from the
  same view repeats it, since the bias is geometric.)
* **Limitation.** The small hole's critical view C loses about 7 % of the target per mm the
  camera moves out of the region: C keeps 98 % only while the placement error normal to its
  boundary face stays below about 0.3 mm, i.e. while hand-eye calibration and localization
  are good to a few tenths of a millimetre (seed 0: 0.07 mm and 0.2 mm).
* **Critical viewpoint rule.** A critical view must be on the occlusion boundary with the
  occluding edge touching the target's image, and must survive the placement error of the
  cell (a robot placed with an estimated hand-eye transform and an estimated part pose is off
  by ~0.1-0.2 mm). With ``delta = PLACEMENT_BUDGET`` (0.25 mm, part units mm) and ``n`` the
  outward normal of the boundary face at the candidate ``p`` (the camera looking at the
  target centre from every point), a candidate is *accepted* when
  ``f(p) == 1`` (inside), ``f(p + delta n) <= 1 - TOUCH_MIN`` (a move of the placement
  budget out of the region hides at least 1e-4 of the target, above the coarse measure's
  noise: the occluder's edge touches the target's image) and
  ``f(p + delta n) >= 0.98`` (the same move still sees 98 %). The critical view of
  ``plan_viewpoints`` is taken when accepted; otherwise (e.g. the small hole, whose critical
  view lies next to the plate, where sight lines graze the hole's edge and 0.25 mm hides a
  third of the target) points on the component's occlusion-boundary triangles are tried: a
  pool of ``pool`` area-weighted points (deterministic for the seed), each put exactly on the
  boundary by bisection on ``plan.contains`` along its face normal and at least the target's
  size from its centre (as ``plan_viewpoints`` requires); per boundary triangle the point
  farthest from the target centre is kept (the farther the camera from the occluding edge,
  the less a placement error moves the edge's shadow over the target), and up to
  ``n_candidates`` of them, farthest first, are scored. The accepted one with the largest
  ``f(p + delta n)`` (the least sensitive to placement error) is used. Scoring uses a coarse
  ``measure_seen`` (20 000 samples); the reported fractions use the full one.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

import planner
from planner import scenes
from planner.camera import Camera, look_at
from planner.io.files import write_bytes_atomic
from planner.plan import Plan
from planner.render import encode_png, measure_seen
from planner.viewpoints import (
    ViewConstraints,
    Viewpoint,
    ViewpointError,
    off_workspace_faces,
    plan_viewpoints,
)

#: margin (px) by which the target must lie inside the image at the planned views
FOV_MARGIN_PX = 5.0
from robot_adapter.simulation import SimulatedCell, ViewOutcome
from robot_adapter.transforms import gripper2world_for_view, scale_translation

__all__ = [
    "PLACEMENT_BUDGET",
    "TOUCH_MIN",
    "LOCALIZATION_MAX_RMS_PX",
    "LOCALIZATION_TILTS_DEG",
    "MIN_CRITICAL_SEEN",
    "CriticalChoice",
    "front_occluders",
    "hole_of",
    "choose_critical",
    "run_experiment",
]

#: outward camera displacement (part units, mm) a critical view must tolerate; about 1.5 x
#: the placement error the simulated calibration and localization give (0.1-0.2 mm)
PLACEMENT_BUDGET = 0.25
#: a critical view still sees at least this fraction of the target (the issue's check)
MIN_CRITICAL_SEEN = 0.98
#: a localization whose PnP reprojection RMS (px) exceeds this is redone from a new image:
#: the blob centres fit to ~0.01 px, while a biased blob centre (seen in 2 of 6 trial runs:
#: 3.5 px off, RMS 0.8-0.9 px, the part 1.4 deg / 4 mm off) does not
LOCALIZATION_MAX_RMS_PX = 0.1
#: camera tilts from vertical (deg) of the successive localization views
LOCALIZATION_TILTS_DEG = (15.0, 10.0, 20.0)
#: a critical view's occluder must hide at least this fraction of the target after the
#: outward move (above the coarse measure's sampling noise): the edge visibly touches
TOUCH_MIN = 1e-4
#: samples of the coarse seen-fraction measure used to score candidates
_SCORE_SAMPLES = 20_000


def front_occluders(mesh: trimesh.Trimesh, target_normal: np.ndarray, target_point: np.ndarray) -> trimesh.Trimesh:
    """The triangles of ``mesh`` that can hide a target seen from its front.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Part units.
    target_normal : (3,)
        Unit front normal of the target's plane.
    target_point : (3,)
        A point of the target's plane (part units).

    Returns
    -------
    trimesh.Trimesh
        Triangles with at least one vertex strictly in front of the plane (tolerance 1e-9
        x the mesh's extent); the others cannot occlude (see the module docstring).
    """
    n = np.asarray(target_normal, dtype=np.float64)
    h = (np.asarray(mesh.triangles) - np.asarray(target_point, dtype=np.float64)) @ n
    tol = 1e-9 * float(np.max(mesh.extents))
    keep = np.any(h > tol, axis=1)
    return trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)[keep], process=False)


def hole_of(position: np.ndarray, centroid: np.ndarray) -> str:
    """Which hole of the Figure-9 plate the sight line ``position -> centroid`` crosses at the
    plate's top (``"small"``, ``"large"`` or ``"none"``); positions in mm."""
    from shapely.geometry import Point, Polygon

    z = scenes.ENCLOSURE[2]
    p, c = np.asarray(position, float), np.asarray(centroid, float)
    if p[2] <= c[2]:
        return "none"
    s = (p[2] - z) / (p[2] - c[2])
    xy = p[:2] + s * (c[:2] - p[:2])
    (cx, cy), side = scenes.SMALL_HOLE
    h = side / 2
    if Polygon([(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]).covers(Point(*xy)):
        return "small"
    if Polygon(scenes.LARGE_HOLE).covers(Point(*xy)):
        return "large"
    return "none"


@dataclass
class CriticalChoice:
    """A critical viewpoint chosen by the rule of the module docstring.

    Attributes
    ----------
    position : (3,)
        Camera centre on the occlusion boundary (inner side), part units.
    normal : (3,)
        Outward unit normal of the boundary face there.
    source : str
        ``"plan_viewpoints"`` or ``"boundary_sample"``.
    seen_at : float
        Coarse seen fraction at ``position`` (1.0).
    seen_beyond : float
        Coarse seen fraction at ``position + PLACEMENT_BUDGET * normal`` (in
        [0.98, 1 - TOUCH_MIN] when accepted).
    accepted : bool
        Whether the rule's conditions hold (False only when no candidate passed; the best
        one is returned anyway).
    candidates : int
        Candidates scored.
    """

    position: np.ndarray
    normal: np.ndarray
    source: str
    seen_at: float
    seen_beyond: float
    accepted: bool
    candidates: int

    def to_dict(self) -> dict[str, Any]:
        return {"position": self.position.tolist(), "normal": self.normal.tolist(), "source": self.source,
                "seen_at": self.seen_at, "seen_beyond": self.seen_beyond, "step_beyond": PLACEMENT_BUDGET,
                "accepted": self.accepted, "candidates": self.candidates}


def _occlusion_triangles(plan: Plan, comp_index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The component's boundary triangles not on a workspace face: (m, 3, 3) triangles, (m, 3)
    outward normals, (m,) areas."""
    m = plan.components[comp_index].mesh
    keep = off_workspace_faces(m, plan.workspace)
    return np.asarray(m.triangles)[keep], np.asarray(m.face_normals)[keep], np.asarray(m.area_faces)[keep]


def _onto_boundary(plan: Plan, p: np.ndarray, n: np.ndarray, half: float) -> np.ndarray | None:
    """Bisect on ``plan.contains`` between ``p - half n`` and ``p + half n``; the inner end, or
    None when the bracket does not straddle the boundary."""
    a, b = p - half * n, p + half * n
    ins = plan.contains(np.vstack([a, b]))
    if not ins[0] or ins[1]:
        return None
    for _ in range(48):
        mid = 0.5 * (a + b)
        if plan.contains(mid[None])[0]:
            a = mid
        else:
            b = mid
    return a


def choose_critical(plan: Plan, viewpoint: Viewpoint, camera: Camera, occluders: trimesh.Trimesh,
                    n_candidates: int = 12, pool: int = 400, seed: int = 0) -> CriticalChoice:
    """Choose the critical viewpoint of ``viewpoint.component`` (rule: module docstring).

    Parameters
    ----------
    plan : Plan
    viewpoint : Viewpoint
        The component's critical viewpoint from :func:`plan_viewpoints` (tried first).
    camera : Camera
    occluders : trimesh.Trimesh
        What may hide the target (:func:`front_occluders`), part units.
    n_candidates : int
        Boundary samples scored (at most one per boundary triangle) when the planner's own
        critical view is not accepted.
    pool : int
        Boundary points generated (cheap: bisection on ``plan.contains``) to pick them from.
    seed : int

    Returns
    -------
    CriticalChoice
    """
    t = plan.target
    c = t.centroid

    def f(p: np.ndarray) -> float:
        return measure_seen(camera, look_at(p, c), occluders, t.polygon, t.holes,
                            min_samples=_SCORE_SAMPLES).fraction

    tri, nrm, area = _occlusion_triangles(plan, viewpoint.component)
    best: tuple[tuple[int, float], CriticalChoice] | None = None
    scored = 0

    def score(p: np.ndarray, n: np.ndarray, source: str) -> CriticalChoice:
        nonlocal best, scored
        scored += 1
        fa = f(p)
        fb = f(p + PLACEMENT_BUDGET * n) if fa >= 1.0 else 0.0
        ok = fa >= 1.0 and MIN_CRITICAL_SEEN <= fb <= 1.0 - TOUCH_MIN
        ch = CriticalChoice(np.asarray(p, float), np.asarray(n, float), source, fa, fb, ok, 0)
        key = (int(ok), fb if fb <= 1.0 - TOUCH_MIN else -1.0)
        if best is None or key > best[0]:
            best = (key, ch)
        return ch

    # 1. the planner's own critical viewpoint, with the normal of its nearest boundary face
    p0 = np.asarray(viewpoint.position, float)
    if len(tri):
        bmesh = trimesh.Trimesh(tri.reshape(-1, 3), np.arange(len(tri) * 3).reshape(-1, 3), process=False)
        _, _, fid = trimesh.proximity.closest_point(bmesh, p0[None])
        first = score(p0, nrm[int(fid[0])], "plan_viewpoints")
        if first.accepted:
            first.candidates = scored
            return first
    # 2. samples on the occlusion boundary: a pool of area-weighted points put on the
    # boundary, the farthest from the target centre per boundary triangle (the farther the
    # camera from the occluding edge, the less a placement error moves the edge's shadow over
    # the target), scored farthest first
    rng = np.random.default_rng(seed)
    if len(tri):
        half = 1e-3 * plan.workspace.diagonal
        far: dict[int, tuple[float, np.ndarray]] = {}
        ks = rng.choice(len(tri), size=pool, p=area / area.sum())
        ws = rng.dirichlet([1.0, 1.0, 1.0], size=pool)
        for k, w in zip(ks, ws):
            p = _onto_boundary(plan, w @ tri[k], nrm[k], half)
            if p is None or np.any(p < plan.workspace.lo) or np.any(p > plan.workspace.hi):
                continue
            dist = float(np.linalg.norm(p - c))
            if dist < t.size:
                continue
            if int(k) not in far or dist > far[int(k)][0]:
                far[int(k)] = (dist, p)
        for k, (_, p) in sorted(far.items(), key=lambda kv: -kv[1][0])[:n_candidates]:
            score(p, nrm[k], "boundary_sample")
    if best is None:
        raise ViewpointError(f"component {viewpoint.component}: no point on its occlusion boundary to choose "
                             "a critical view from", kind="no_viewpoint")
    out = best[1]
    out.candidates = scored
    return out


def _view_record(name: str, out: ViewOutcome, cell: SimulatedCell, occluders: trimesh.Trimesh,
                 extra: dict[str, Any]) -> dict[str, Any]:
    d = out.to_dict()
    m = measure_seen(cell.camera, out.reached_camera2object, occluders, cell.target_polygon, cell.holes)
    d["seen_fraction_full_mesh"] = d["seen_fraction"]
    d["seen_fraction"] = m.fraction
    d["seen_samples"], d["target_samples"] = m.seen_samples, m.target_samples
    d["program_final_positions"] = [float(v) for v in out.program.final_positions]
    d["view_positions"] = [float(v) for v in out.program.waypoint(f"view:{name}").positions]
    d["position_unit"] = "mm (part units, object frame)"
    d["image"] = f"{name}.png"
    d.update(extra)
    return d


def run_experiment(out_dir: str | Path | None = None, seed: int = 0, calibration_poses: int = 12,
                   n_candidates: int = 12, localization_attempts: int = 3) -> dict[str, Any]:
    """Run the seed's experiment in simulation and (optionally) write its files.

    Parameters
    ----------
    out_dir : path, optional
        Folder for ``A.png`` ... ``D.png`` (camera resolution, RGB) and ``report.json``;
        nothing is written when None.
    seed : int
        Seed of the viewpoint sampling, the critical-view candidates and the simulation
        (pixel noise, robot).
    calibration_poses : int
        Robot poses of the simulated hand-eye calibration.
    n_candidates : int
        See :func:`choose_critical`.
    localization_attempts : int
        Localizations tried (views of :data:`LOCALIZATION_TILTS_DEG`) until the PnP
        reprojection RMS is at most
        :data:`LOCALIZATION_MAX_RMS_PX`; the last one is used.

    Returns
    -------
    dict
        The report: ``views`` (A-D: ``name``, ``kind``, ``hole``, ``seen_fraction``,
        ``planned_position`` / ``reached_position`` (mm, object frame),
        ``program_final_positions`` (joint program's last point, m / rad),
        ``final_joint_positions`` (joint state reached), ...), ``calibration``
        (``rotation_error_deg``, ``translation_error`` in m, against the true
        camera-to-gripper), ``localization`` (same, against the true object pose),
        ``timings`` (s), ``critical_rule``.
    """
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, workspace=ws)
    cam = Camera.javelin()
    # the whole target must be inside the image, as in the seed's figures
    vps = plan_viewpoints(plan, camera=cam, constraints=ViewConstraints(fov_margin_px=FOV_MARGIN_PX), seed=seed)
    times["plan"] = time.perf_counter() - t0
    c = target.centroid
    occ = front_occluders(part.mesh, target.normal, target.polygon[0])

    by_hole: dict[str, dict[str, Viewpoint]] = {}
    for v in vps:
        by_hole.setdefault(hole_of(v.position, c), {})[v.kind] = v
    missing = [h for h in ("small", "large") if set(by_hole.get(h, {})) != {"comfortable", "critical"}]
    if missing:
        raise ViewpointError(f"no comfortable + critical viewpoint pair through the {missing} hole(s)")

    t1 = time.perf_counter()
    crit = {h: choose_critical(plan, by_hole[h]["critical"], cam, occ, n_candidates=n_candidates, seed=seed)
            for h in ("small", "large")}
    times["choose_critical"] = time.perf_counter() - t1

    t1 = time.perf_counter()
    cell = SimulatedCell(part.mesh, target.polygon, target.holes, camera=cam, rng=seed)
    cell.calibrate(n_poses=calibration_poses)
    times["calibrate"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    attempts: list[dict[str, float]] = []
    for tilt in LOCALIZATION_TILTS_DEG[: max(1, localization_attempts)]:
        res = cell.localize(tilt_deg=tilt)
        attempts.append({"tilt_deg": tilt, "rms_px": float(res.rms_px)})
        if res.rms_px <= LOCALIZATION_MAX_RMS_PX:
            break
    times["localize"] = time.perf_counter() - t1

    plan_views = [
        ("A", "comfortable", "small", by_hole["small"]["comfortable"].camera2object, None),
        ("B", "comfortable", "large", by_hole["large"]["comfortable"].camera2object, None),
        ("C", "critical", "small", look_at(crit["small"].position, c), crit["small"]),
        ("D", "critical", "large", look_at(crit["large"].position, c), crit["large"]),
    ]
    views: list[dict[str, Any]] = []
    images: dict[str, bytes] = {}
    t1 = time.perf_counter()
    for name, kind, hole, c2o, ch in plan_views:
        out = cell.run_view(name, c2o, kind=kind)
        g2w = gripper2world_for_view(cell.object2world, scale_translation(out.commanded_camera2object, cell.units_to_m),
                                     cell.camera2gripper)
        extra: dict[str, Any] = {"hole": hole, "planned_gripper2world": g2w.tolist()}
        if ch is not None:
            n = ch.normal
            beyond = measure_seen(cam, look_at(out.reached_camera2object[:3, 3] + PLACEMENT_BUDGET * n, c), occ,
                                  target.polygon, target.holes).fraction
            extra["critical"] = ch.to_dict()
            extra["edge_touch"] = {"step": PLACEMENT_BUDGET, "seen_fraction_beyond_reached": beyond,
                                   "touches": bool(beyond < 1.0 or ch.seen_beyond < 1.0)}
        views.append(_view_record(name, out, cell, occ, extra))
        images[name] = encode_png(out.image)
    times["views"] = time.perf_counter() - t1
    errs = cell.errors()
    times["total"] = time.perf_counter() - t0
    report: dict[str, Any] = {
        "scene": "figure9",
        "seed": seed,
        "camera": cam.to_dict(),
        "views": views,
        "calibration": errs["calibration"],
        "localization": {**errs["localization"], "attempts": attempts,
                         "max_rms_px": LOCALIZATION_MAX_RMS_PX},
        "critical_rule": (f"critical view on the occlusion boundary with f(p) = 1 and {MIN_CRITICAL_SEEN} <= "
                          f"f(p + {PLACEMENT_BUDGET} n) <= 1 - {TOUCH_MIN} (n outward boundary normal, mm); "
                          "the planner's own critical view if it passes, else the least sensitive of the "
                          "boundary samples"),
        "timings": times,
    }
    if out_dir is not None:
        d = Path(out_dir)
        for name, data in images.items():
            write_bytes_atomic(d / f"{name}.png", data)
        write_bytes_atomic(d / "report.json", (json.dumps(report, indent=2) + "\n").encode())
    return report
