"""One unit table, one atomic writer, one table of mesh formats, for the whole project."""

from __future__ import annotations

import copy
import os
import threading
import typing
from pathlib import Path

import numpy as np
import pytest

import planner
from planner import scenes
from planner.camera import Camera
from planner.io import files, mesh
from planner.units import METRES_PER_UNIT, metres_per_unit, unit_mm_of
from planner.viewpoints import ViewConstraints, evaluate_constraints


# ------------------------------------------------------------------------------ units
@pytest.mark.parametrize("name, mm", [
    ("mm", 1.0), ("millimetre", 1.0), ("millimetres", 1.0), ("millimeters", 1.0),
    ("cm", 10.0), ("centimeters", 10.0), ("m", 1000.0), ("metre", 1000.0), ("metres", 1000.0),
    ("in", 25.4), ("inches", 25.4), ("ft", 304.8), ("foot", 304.8), ("feet", 304.8),
    ("um", 1e-3), ("micron", 1e-3), ("microns", 1e-3), (" MM ", 1.0), ("Feet", 304.8),
])
def test_unit_mm_of_knows_every_unit_name(name: str, mm: float) -> None:
    assert unit_mm_of(name) == pytest.approx(mm, rel=1e-12)


def test_unit_mm_of_and_metres_per_unit_read_one_table() -> None:
    for name, metres in METRES_PER_UNIT.items():
        assert metres_per_unit(name)[0] == metres
        assert unit_mm_of(name) == pytest.approx(1e3 * metres, rel=1e-12)


@pytest.mark.parametrize("units", [None, "", "furlong"])
def test_missing_or_unknown_units_are_millimetres_everywhere(units: str | None) -> None:
    scale, how = metres_per_unit(units)
    assert scale == 1e-3 and "assumed millimetres" in how
    assert unit_mm_of(units) == 1.0


def test_the_api_accepts_exactly_the_planner_unit_names() -> None:
    from service import planning

    assert planning.UNIT_METRES == METRES_PER_UNIT


@pytest.fixture(scope="module")
def figure9_plan() -> planner.Plan:
    part, target, ws = scenes.figure9()
    return planner.plan_visibility(part, target, workspace=ws)


@pytest.mark.parametrize("units, mm", [("feet", 304.8), ("ft", 304.8), ("metres", 1000.0),
                                       ("millimetres", 1.0), ("centimeters", 10.0), ("microns", 1e-3)])
def test_depth_of_field_converts_the_part_units(figure9_plan: planner.Plan, units: str, mm: float) -> None:
    """The depth of field compares distances in mm: for a part declared in ``units`` they are
    the part-unit distances times the unit's length (they were taken as mm for "feet",
    "metres", "millimetres" and others before the unit table was one)."""
    camera = Camera.javelin()
    cons = ViewConstraints(depth_of_field=True)
    pts = np.array([c.centroid for c in figure9_plan.components])
    in_mm = evaluate_constraints(figure9_plan, camera, cons, pts)["depth_of_field"]["value"]
    plan = copy.copy(figure9_plan)
    plan.part = copy.copy(figure9_plan.part)
    plan.part.units = units
    got = evaluate_constraints(plan, camera, cons, pts)["depth_of_field"]["value"]
    np.testing.assert_allclose(got, in_mm * mm, rtol=1e-12)


# ----------------------------------------------------------------------- atomic writes
def test_write_bytes_atomic_writes_and_replaces(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "plan.glb"
    files.write_bytes_atomic(path, b"one")
    files.write_bytes_atomic(path, b"two")
    assert path.read_bytes() == b"two"
    assert sorted(p.name for p in path.parent.iterdir()) == ["plan.glb"]


def test_write_bytes_atomic_gives_the_mode_of_a_plain_open(tmp_path: Path) -> None:
    files.write_bytes_atomic(tmp_path / "atomic", b"x")
    (tmp_path / "plain").write_bytes(b"x")
    assert (tmp_path / "atomic").stat().st_mode == (tmp_path / "plain").stat().st_mode


def test_threads_writing_one_path_do_not_collide(tmp_path: Path) -> None:
    """Each write has its own temporary file: 8 threads x 25 writes of one path all succeed,
    the file holds one whole payload, and no temporary file is left."""
    path = tmp_path / "shared.json"
    payloads = [bytes([65 + k]) * (1000 + k) for k in range(8)]
    errors: list[BaseException] = []
    start = threading.Barrier(len(payloads))

    def work(data: bytes) -> None:
        start.wait()
        try:
            for _ in range(25):
                files.write_bytes_atomic(path, data)
        except BaseException as exc:  # noqa: BLE001 - collected and asserted on below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(p,)) for p in payloads]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert path.read_bytes() in payloads
    assert [p.name for p in tmp_path.iterdir()] == ["shared.json"]


def test_a_failed_write_leaves_no_file_behind(tmp_path: Path) -> None:
    """Replacing a directory fails: the error comes out and no temporary file stays."""
    (tmp_path / "plan.glb").mkdir()
    with pytest.raises(OSError):
        files.write_bytes_atomic(tmp_path / "plan.glb", b"data")
    assert [p.name for p in tmp_path.iterdir()] == ["plan.glb"]
    assert not any(n.startswith(files.TMP_PREFIX) for n in os.listdir(tmp_path))


def test_artifacts_use_the_one_writer() -> None:
    from service import artifacts

    assert artifacts.write_bytes_atomic is files.write_bytes_atomic
    assert not hasattr(artifacts, "atomic_write")


# ------------------------------------------------------------------------ mesh formats
def test_the_api_reads_the_planner_format_tables() -> None:
    from service import api

    assert api.MEDIA_TYPES is mesh.MEDIA_TYPES
    assert api.FORMAT_MEDIA is mesh.FORMAT_MEDIA_TYPES
    assert set(api.EXTENSIONS) == set(mesh.MESH_TYPES)
    formats = set(typing.get_args(api.PartFormat))
    assert formats == set(api.EXTENSIONS.values()) == set(mesh.FORMAT_MEDIA_TYPES)
    assert set(mesh.MEDIA_TYPES.values()) <= formats


@pytest.mark.parametrize("name, media_type, want", [
    ("part.STP", None, "step"), ("part.off", None, "off"), (None, "model/x-off", "off"),
    (None, "application/vnd.ms-pki.stl; charset=binary", "stl"), ("part.txt", "model/3mf", "3mf"),
    ("part.txt", None, None),
])
def test_file_type_from_names_and_media_types(name: str | None, media_type: str | None,
                                              want: str | None) -> None:
    assert mesh.file_type_from(name, media_type) == want
