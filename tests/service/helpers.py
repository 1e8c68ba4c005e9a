"""Helpers the service tests share (plain functions; the fixtures are in ``conftest.py``).

Import them as ``from tests.service.helpers import assert_problem, wait_final``.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import struct
import subprocess
import sys
import time
import uuid
import zipfile
from pathlib import Path
from typing import Any

import httpx

from service.store import PartRecord
from service.testing import gltf_validator_report
from tests import ROOT

#: The local PostgreSQL the store tests use (``.ci/services.sh`` starts it); tests that use
#: it carry the ``postgres`` marker and fail, not skip, when it does not answer.
PG_URL = os.environ.get("VISPLAN_TEST_POSTGRES", "postgresql+psycopg://postgres@127.0.0.1:5432/test")

#: The statuses after which a plan changes no more.
FINAL = ("succeeded", "failed", "canceled")


@functools.cache
def figure9_stl() -> bytes:
    """The Figure-9 part (``planner.scenes.figure9``) as binary STL bytes, made once."""
    import planner.scenes

    part, _, _ = planner.scenes.figure9()
    return bytes(part.mesh.export(file_type="stl"))


def assert_problem(r: httpx.Response, status: int) -> dict[str, Any]:
    """``r`` is an RFC 9457 problem with ``status``: problem+json, status, title, type and a
    readable detail. Returns the body."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers
    body: dict[str, Any] = r.json()
    assert body["status"] == status
    assert body["title"] and body["type"]
    assert isinstance(body["detail"], str) and len(body["detail"]) > 20, body
    return body


def upload(http: httpx.Client, data: bytes | None = None, name: str = "figure9.stl",
           units: str = "mm") -> str:
    """Upload a part (the Figure-9 part by default) as the raw body; its id. New or known
    bytes both do (201 or 200)."""
    r = http.post("/v1/parts", params={"filename": name, "units": units},
                  content=figure9_stl() if data is None else data)
    assert r.status_code in (200, 201), r.text
    return str(r.json()["id"])


def submit(http: httpx.Client, part_id: str, face_id: int = 0, **fields: Any) -> str:
    """Submit a plan of one face of a part (202); its id."""
    r = http.post("/v1/plans", json={"part_id": part_id, "target": {"face_id": face_id}, **fields})
    assert r.status_code == 202, r.text
    return str(r.json()["id"])


def wait_final(http: httpx.Client, plan_id: str, timeout: float = 120,
               collection: str = "plans") -> dict[str, Any]:
    """Poll a plan (or, with ``collection="coverages"``, a coverage) until it is succeeded,
    failed or canceled; its status. Fails after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        st: dict[str, Any] = http.get(f"/v1/{collection}/{plan_id}").json()
        if st["status"] in FINAL:
            return st
        assert time.monotonic() < deadline, f"{plan_id} not final after {timeout} s: {st}"
        time.sleep(0.1)


def read_glb(glb: bytes) -> tuple[dict[str, Any], bytes]:
    """The JSON and BIN chunks of a GLB."""
    assert glb[:4] == b"glTF"
    json_len, kind = struct.unpack_from("<II", glb, 12)
    assert kind == 0x4E4F534A  # "JSON"
    doc = json.loads(glb[20:20 + json_len])
    bin_len, kind = struct.unpack_from("<II", glb, 20 + json_len)
    assert kind == 0x004E4942  # "BIN"
    start = 28 + json_len
    return doc, glb[start:start + bin_len]


def assert_valid_glb(glb: bytes) -> dict[str, Any]:
    """The Khronos validator finds no error in ``glb``; its report."""
    assert glb[:4] == b"glTF"
    report = gltf_validator_report(glb)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    return report


def wheel_files(tmp_path: Path) -> set[str]:
    """Build visplan's wheel from a copy of the sources (pip, isolated build, as a
    non-editable install would) and return the names of the files in it."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for pkg in ("planner", "robot_adapter", "service"):
        shutil.copytree(ROOT / pkg, src / pkg,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    out = tmp_path / "wheel"
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out),
                        str(src)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    (wheel,) = out.glob("visplan-*.whl")
    return set(zipfile.ZipFile(wheel).namelist())


def part_record(owner: str = "") -> PartRecord:
    """A store record of a made-up part (a unit cube's numbers) with a new id."""
    return PartRecord(id="prt_" + uuid.uuid4().hex[:8], owner=owner, sha256="0" * 64,
                      filename="a.stl", format="stl", units="mm", size_bytes=10,
                      triangle_count=12, vertex_count=8, face_count=6,
                      bounds=[[0, 0, 0], [1, 1, 1]], watertight=True, created_at=time.time())


def drop_pg_schema(schema: str) -> None:
    """Drop a PostgreSQL schema a test made at :data:`PG_URL`, with all in it."""
    import sqlalchemy as sa

    engine = sa.create_engine(PG_URL)
    try:
        with engine.begin() as c:
            c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE'))
    finally:
        engine.dispose()


def console_script(name: str, what: str) -> list[str]:
    """The command ``name`` of this interpreter's environment (or of PATH), as an argv
    prefix; fails naming ``what`` when the test extra is not installed."""
    here = Path(sys.executable).parent / name
    exe = str(here) if here.is_file() else shutil.which(name)
    if exe is None:
        raise RuntimeError(f"{what} ({name}) is missing: pip install -e '.[test]'")
    return [exe]
