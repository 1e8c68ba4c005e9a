"""Every real part either plans or fails with a typed error; none crashes or hangs.

Each mesh runs in its own subprocess (this file run as a script) with a timeout, so a hang
or a hard crash (segfault in a native library) fails that test instead of the suite.
Targets are chosen by fixed rules (``_pick_faces``): the largest planar face, and the
largest face with part geometry in front of it.
Also: invalid inputs raise ``PartError`` with the right ``kind``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from tests import MESH_DIR, ROOT

MESH_FILES = sorted(
    p.name for p in MESH_DIR.iterdir() if p.is_file() and p.suffix.lower() not in (".md",)
)
TIMEOUT_S = 300
#: meshes that took more than 5 s here (2 cores): large triangle counts, STEP via cascadio,
#: many target pieces (counter.unitsmm.STL, 83,750 triangles, took 73 s)
SLOW = {"counter.unitsmm.STL", "box_sides.STEP", "plate_holes.STL", "ADIS16480.STL",
        "octagonal_pocket.stl", "featuretype.STEP"}


def _pick_faces(part) -> dict:
    """Target faces by fixed rules: the largest face, and the largest face with at least 1%
    of the part's vertices more than 1e-3 x the part size in front of it (ties by id)."""
    faces = sorted(part.faces, key=lambda f: (-f.area, f.id))
    v = np.asarray(part.mesh.vertices)
    ext = float(np.ptp(part.bounds, axis=0).max())
    picks = {"largest": faces[0]}
    for f in faces:
        if ((v - f.centroid) @ f.normal > 1e-3 * ext).mean() >= 0.01:
            picks["largest_occluded"] = f
            break
    return picks


def _plan_one(planner, part, face) -> dict:
    try:
        target = planner.Target.from_face(part, face.id)
        plan = planner.plan_visibility(part, target)
    except planner.VisplanError as exc:
        return dict(face=int(face.id), status="typed_error", type=type(exc).__name__,
                    kind=exc.kind, message=str(exc))
    V, O = plan.visible_region, plan.occluded_region
    ws = plan.workspace
    pts = np.random.default_rng(0).uniform(ws.lo, ws.hi, size=(200, 3))
    inside = np.asarray(plan.contains(pts))
    return dict(
        face=int(face.id),
        status="planned",
        target_pieces=len(target.pieces),
        visible_watertight=bool(len(V.faces) == 0 or V.is_watertight),
        occluded_watertight=bool(len(O.faces) == 0 or O.is_watertight),
        visible_volume=float(V.volume) if len(V.faces) else 0.0,
        occluded_volume=float(O.volume) if len(O.faces) else 0.0,
        component_volumes=[float(c.volume) for c in plan.components],
        workspace_volume=float(ws.volume),
        contains_shape=list(inside.shape),
        contains_dtype=str(inside.dtype),
        seconds=round(float(plan.stats["timings_s"]["total"]), 3),
        warnings=list(plan.warnings),
    )


def _worker(path: str) -> int:
    """Plan one mesh and print a JSON line describing the outcome (run in a subprocess)."""
    import planner

    out: dict = {"file": os.path.basename(path)}
    try:
        part = planner.load_part(path)
    except planner.VisplanError as exc:
        out.update(status="typed_error", type=type(exc).__name__, kind=exc.kind,
                   message=str(exc))
        print(json.dumps(out))
        return 0
    out.update(status="loaded", triangles=int(len(part.mesh.faces)), faces=len(part.faces))
    out["plans"] = {rule: _plan_one(planner, part, f) for rule, f in _pick_faces(part).items()}
    print(json.dumps(out))
    return 0


def run_worker(name: str) -> dict:
    env = dict(os.environ)
    # the caller's PYTHONPATH first (it may point at another planner checkout), then the repo
    env["PYTHONPATH"] = os.pathsep.join(
        [p for p in (env.get("PYTHONPATH", ""), str(ROOT)) if p]
    )
    try:
        proc = subprocess.run(
            [sys.executable, __file__, str(MESH_DIR / name)],
            capture_output=True, text=True, timeout=TIMEOUT_S, env=env,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"{name}: planning did not finish within {TIMEOUT_S} s (hang?)")
    assert proc.returncode == 0, (
        f"{name}: crashed with exit code {proc.returncode}\n{proc.stderr[-4000:]}"
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"{name}: no result printed\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"
    return json.loads(lines[-1])


def _check_typed(res: dict) -> None:
    import planner.errors as errors

    cls = getattr(errors, res["type"], None)
    assert cls is not None and issubclass(cls, errors.VisplanError), res
    assert res["kind"] and res["message"], res


def check_outcome(name: str, res: dict) -> None:
    if res["status"] == "typed_error":
        _check_typed(res)
        return
    assert res["status"] == "loaded", res
    assert res["plans"], res
    for rule, r in res["plans"].items():
        if r["status"] == "typed_error":
            _check_typed(r)
            continue
        assert r["status"] == "planned", (rule, r)
        assert r["visible_watertight"] and r["occluded_watertight"], (rule, r)
        assert r["contains_shape"] == [200] and r["contains_dtype"] == "bool", (rule, r)
        v, o, w = r["visible_volume"], r["occluded_volume"], r["workspace_volume"]
        assert v >= 0 and o >= 0 and v + o <= w * (1 + 1e-9), (rule, r)
        assert abs(sum(r["component_volumes"]) - v) <= 1e-9 * w, (rule, r)
        if rule == "largest_occluded":
            assert o > 0, (rule, "geometry in front of the target but nothing occluded", r)


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in MESH_FILES],
)
def test_real_part_plans_or_typed_error(name):
    res = run_worker(name)
    print(json.dumps(res))
    check_outcome(name, res)


# ------------------------------------------------------------------ invalid inputs

@pytest.fixture(scope="module")
def planner_mod():
    import planner  # a failing import is a broken install: an error, not a skip

    return planner


def _expect_part_error(planner_mod, kind, *args, **kwargs):
    with pytest.raises(planner_mod.PartError) as info:
        planner_mod.load_part(*args, **kwargs)
    assert info.value.kind == kind, f"kind {info.value.kind!r}, expected {kind!r}: {info.value}"
    assert str(info.value), "the error must say what is wrong"
    return info.value


def test_empty_file(planner_mod, tmp_path):
    p = tmp_path / "empty.stl"
    p.write_bytes(b"")
    _expect_part_error(planner_mod, "empty", str(p))


def test_empty_bytes(planner_mod):
    _expect_part_error(planner_mod, "empty", b"", file_type="stl")


def test_garbage_bytes(planner_mod, tmp_path):
    rng = np.random.default_rng(0)
    p = tmp_path / "garbage.stl"
    p.write_bytes(rng.integers(0, 256, size=1001, dtype=np.uint8).tobytes())
    _expect_part_error(planner_mod, "unreadable", str(p))


def test_garbage_obj_text(planner_mod, tmp_path):
    # OBJ readers skip unknown statements, so a text file without v/f lines is either
    # "unreadable" or a file with nothing in it: any of these kinds is right
    p = tmp_path / "garbage.obj"
    p.write_text("this is not\na mesh at all\n\x00\x01\x02")
    err = pytest.raises(planner_mod.PartError, planner_mod.load_part, str(p)).value
    assert err.kind in ("unreadable", "no_faces", "empty"), err.kind


def test_nan_coordinates_file(planner_mod, tmp_path):
    p = tmp_path / "nan.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    _expect_part_error(planner_mod, "non_finite", str(p))


def test_nan_coordinates_mesh(planner_mod):
    box = trimesh.creation.box()
    v = np.array(box.vertices)
    v[3, 1] = np.nan
    mesh = trimesh.Trimesh(v, box.faces, process=False)
    _expect_part_error(planner_mod, "non_finite", mesh)


def test_inf_coordinates_mesh(planner_mod):
    box = trimesh.creation.box()
    v = np.array(box.vertices)
    v[0, 2] = np.inf
    _expect_part_error(planner_mod, "non_finite", trimesh.Trimesh(v, box.faces, process=False))


def test_vertices_without_faces_file(planner_mod, tmp_path):
    p = tmp_path / "points.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n")
    _expect_part_error(planner_mod, "no_faces", str(p))


def test_vertices_without_faces_mesh(planner_mod):
    mesh = trimesh.Trimesh(np.eye(3), np.zeros((0, 3), dtype=np.int64), process=False)
    _expect_part_error(planner_mod, "no_faces", mesh)


def test_too_many_triangles(planner_mod, mesh_dir):
    path = mesh_dir / "angle_block.STL"
    n = len(trimesh.load(path, force="mesh").faces)
    err = _expect_part_error(planner_mod, "too_large", str(path), max_triangles=n - 1)
    assert str(n - 1) in str(err), "the message should give the limit"
    # at the limit it loads
    assert len(planner_mod.load_part(str(path), max_triangles=n).mesh.faces) == n


def test_unsupported_extension(planner_mod, tmp_path):
    p = tmp_path / "part.xyz123"
    p.write_bytes(b"solid x\nendsolid x\n")
    _expect_part_error(planner_mod, "unsupported_format", str(p))


if __name__ == "__main__":
    sys.exit(_worker(sys.argv[1]))
