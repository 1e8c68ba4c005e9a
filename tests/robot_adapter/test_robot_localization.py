"""Object localization: PnP on the part's features, the planar ambiguity, equation 4, and a
rendered image of circular features."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from planner.camera import Camera, look_at
from planner.render import Scene, SceneObject, render
from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER as X
from robot_adapter.errors import LocalizationError
from robot_adapter.localization import associate, detect_blobs, localize_object, object_pose_pnp
from robot_adapter.transforms import (
    invert,
    make_transform,
    rot_x,
    rot_z,
    rotation_from_rpy,
    transform_distance,
    transform_points,
)

CAM = Camera.javelin()
OBJECT2WORLD = make_transform(rot_z(0.4), [0.52, 0.41, 0.0])
# circle centres on the part's top face (z = 30 mm), metres, object frame
FEATURES = np.array([[0.01, 0.01, 0.03], [0.05, 0.012, 0.03], [0.09, 0.01, 0.03], [0.012, 0.06, 0.03],
                     [0.05, 0.058, 0.03], [0.088, 0.062, 0.03]])
RADIUS = 0.004


def _view(eye_obj, roll=0.3):
    c2o = look_at(np.array(eye_obj), FEATURES.mean(axis=0), roll=roll)
    camera2world = OBJECT2WORLD @ c2o
    return camera2world @ invert(X), c2o


def test_exact_features_give_the_object_pose():
    g2w, c2o = _view([0.02, -0.15, 0.3])
    uv = CAM.project_from(c2o, FEATURES)
    res = localize_object(CAM, FEATURES, uv, g2w, X, visible_normal=np.array([0.0, 0.0, 1.0]))
    dt, dr = transform_distance(res.object2world, OBJECT2WORLD)
    assert dt < 1e-9 and dr < 1e-9
    assert res.planar and res.rms_px < 1e-6
    assert np.abs(res.object2camera - invert(c2o)).max() < 1e-9


def test_non_planar_features_use_the_general_solver():
    pts = np.vstack([FEATURES, [[0.05, 0.03, 0.0], [0.0, 0.0, 0.0]]])
    g2w, c2o = _view([0.15, -0.1, 0.28])
    uv = CAM.project_from(c2o, pts)
    res = localize_object(CAM, pts, uv, g2w, X)
    assert not res.planar and res.chosen_by == "only_valid"
    dt, dr = transform_distance(res.object2world, OBJECT2WORLD)
    assert dt < 1e-9 and dr < 1e-9


def test_noisy_features():
    rng = np.random.default_rng(0)
    g2w, c2o = _view([0.1, -0.12, 0.28])
    errs = []
    for _ in range(20):
        uv = CAM.project_from(c2o, FEATURES) + rng.normal(0, 0.3, (len(FEATURES), 2))
        res = localize_object(CAM, FEATURES, uv, g2w, X, visible_normal=np.array([0.0, 0.0, 1.0]))
        errs.append(transform_distance(res.object2world, OBJECT2WORLD))
    e = np.array(errs)
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < 1e-3
    assert math.degrees(np.sqrt(np.mean(e[:, 1] ** 2))) < 0.5


def test_planar_ambiguity_resolved_by_the_prior():
    # a small square far away, almost facing the camera: both IPPE poses fit the noise
    sq = np.array([[-0.01, -0.01, 0.0], [0.01, -0.01, 0.0], [0.01, 0.01, 0.0], [-0.01, 0.01, 0.0]])
    object2camera = make_transform(rot_x(math.radians(12.0)) @ rot_z(0.2), [0.0, 0.0, 1.2])
    uv = CAM.project_from(invert(object2camera), sq) + np.random.default_rng(4).normal(0, 0.3, (4, 2))
    bare = object_pose_pnp(CAM, sq, uv)
    assert bare.planar and len(bare.alternatives) == 2
    a, b = bare.alternatives
    flip = transform_distance(a.object2camera, b.object2camera)[1]
    assert math.degrees(flip) > 10  # two genuinely different tilts
    assert bare.ambiguous
    prior = object2camera @ make_transform(rotation_from_rpy(0.03, -0.02, 0.02))
    res = object_pose_pnp(CAM, sq, uv, prior_object2camera=prior)
    assert res.chosen_by == "prior" and not res.ambiguous
    other = [s for s in res.alternatives if s is not res.alternatives[0]][0]
    err_chosen = transform_distance(res.object2camera, object2camera)[1]
    err_other = transform_distance(other.object2camera, object2camera)[1]
    assert err_chosen < err_other and math.degrees(err_other) > 10
    # and the prior can select the other one too: the rule follows the prior, not the fit
    res2 = object_pose_pnp(CAM, sq, uv, prior_object2camera=other.object2camera)
    assert transform_distance(res2.object2camera, other.object2camera)[1] < 1e-12


def test_visible_side_rule_and_errors():
    g2w, c2o = _view([0.02, -0.15, 0.3])
    uv = CAM.project_from(c2o, FEATURES)
    with pytest.raises(LocalizationError):
        localize_object(CAM, FEATURES, uv, g2w, X, visible_normal=np.array([0.0, 0.0, -1.0]))
    with pytest.raises(LocalizationError):
        object_pose_pnp(CAM, FEATURES[:3], uv[:3])
    with pytest.raises(LocalizationError):
        object_pose_pnp(CAM, FEATURES, uv[:5])
    line = np.column_stack([np.linspace(0, 0.1, 5), np.zeros(5), np.zeros(5)])
    with pytest.raises(LocalizationError, match="collinear"):
        object_pose_pnp(CAM, line, np.random.default_rng(0).uniform(0, 300, (5, 2)))


def _plate_scene() -> Scene:
    plate = trimesh.creation.box(extents=[0.11, 0.08, 0.03])
    plate.apply_translation([0.05, 0.036, 0.015])
    verts = transform_points(OBJECT2WORLD, plate.vertices)
    mesh = trimesh.Trimesh(verts, plate.faces, process=False)
    centres_w = transform_points(OBJECT2WORLD, FEATURES)

    def tex(p):
        d = np.min(np.linalg.norm(p[:, None, :] - centres_w[None, :, :], axis=2), axis=1)
        top = np.abs(p[:, 2] - 0.03) < 1e-6
        out = np.tile([210.0, 210.0, 200.0], (len(p), 1))
        out[top & (d < RADIUS)] = [30.0, 30.0, 30.0]
        return out

    return Scene([SceneObject(mesh, texture=tex)])


def test_localization_from_a_rendered_image():
    g2w, c2o = _view([0.03, -0.12, 0.30], roll=0.2)
    camera2world = g2w @ X
    img = render(CAM, camera2world, _plate_scene(), supersample=3, psf_sigma_px=0.8, noise_sigma=2.0, rng=1)
    blobs = detect_blobs(img, dark=True)
    assert len(blobs) == len(FEATURES)
    # association from a rough prior (2 mm, ~1 deg off), as the seed takes it as known
    prior = OBJECT2WORLD @ make_transform(rotation_from_rpy(0.01, -0.015, 0.02), [0.002, -0.001, 0.0])
    predicted = CAM.project_from(invert(prior) @ camera2world, FEATURES)
    match = associate(blobs, predicted, max_distance_px=20)
    assert np.all(match >= 0) and len(set(match.tolist())) == len(FEATURES)
    uv = blobs[match]
    truth = CAM.project_from(c2o, FEATURES)
    assert np.sqrt(np.mean(np.sum((uv - truth) ** 2, axis=1))) < 0.15
    res = localize_object(CAM, FEATURES, uv, g2w, X, visible_normal=np.array([0.0, 0.0, 1.0]), prior_object2world=prior)
    dt, dr = transform_distance(res.object2world, OBJECT2WORLD)
    assert dt < 5e-4 and math.degrees(dr) < 0.2
