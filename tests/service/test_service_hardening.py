"""Service hardening (issue 13), against real servers: workers that outlive the threadpool
thread that started the server, one server per data folder (lock before any cleanup),
archive uploads with bounded expansion, parsing in a child process, field-named validation
errors, deletes, retention and quotas."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import httpx
import pytest

from service.testing import ServerProcess
from tests import ROOT
from tests.service.helpers import PG_URL, drop_pg_schema, wait_final


def children(pid: int) -> dict[int, str]:
    """Live child processes of ``pid``: pid -> command line."""
    out: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[1]) == pid:
            out[int(d.name)] = cmd
    return out


def worker_pids(server: ServerProcess) -> set[int]:
    """The planning worker processes of a server (spawned multiprocessing children)."""
    assert server.proc is not None
    return {p for p, cmd in children(server.proc.pid).items() if "spawn_main" in cmd}


def rss_bytes(pid: int) -> int:
    """Resident set size of a process."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError(f"no VmRSS for {pid}")


# ------------------------------------------------------------------ workers outlive threads
def test_idle_server_keeps_its_workers(tmp_path: Path, fig9_stl: bytes) -> None:
    """The API's threadpool (anyio) retires threads idle for MAX_IDLE_TIME (10 s) when the
    next call comes; a worker whose PR_SET_PDEATHSIG was armed by such a thread is
    SIGKILLed then. Spread the pool over many threads with a burst of concurrent calls,
    leave it idle for longer than that, make one call (which retires every idle thread but
    the newest), and the workers must be the same processes and run a job first time."""
    import asyncio

    import anyio._backends._asyncio as backend

    idle = backend.WorkerThread.MAX_IDLE_TIME + 2.0
    # a server of its own: its workers are watched while it idles
    with ServerProcess(tmp_path / "data", workers=2,
                       env={"VISPLAN_MAX_ATTEMPTS": "1"}) as srv:
        before = worker_pids(srv)
        assert len(before) == 2, children(srv.proc.pid)  # type: ignore[union-attr]

        async def burst() -> None:
            async with httpx.AsyncClient(base_url=srv.url, timeout=30) as c:
                rs = await asyncio.gather(*(c.get("/readyz") for _ in range(32)))
            assert all(r.status_code == 200 for r in rs)

        asyncio.run(burst())
        time.sleep(idle)
        assert httpx.get(srv.url + "/readyz", timeout=10).status_code == 200  # prunes
        time.sleep(1.0)
        assert worker_pids(srv) == before, "the workers were replaced while the server idled"
        with httpx.Client(base_url=srv.url, timeout=60) as http:
            r = http.post("/v1/parts", params={"filename": "f9.stl", "units": "mm"},
                          content=fig9_stl)
            assert r.status_code == 201, r.text
            r = http.post("/v1/plans", json={"part_id": r.json()["id"],
                                             "target": {"face_id": 0}})
            assert r.status_code == 202, r.text
            st = wait_final(http, r.json()["id"])
        assert st["status"] == "succeeded", st
        assert st["attempts"] == 1, st
        assert worker_pids(srv) == before
        assert "SIGKILL" not in srv.log()


# ------------------------------------------------------------------ one server per folder
def test_second_server_on_live_folder_is_refused_cleanly(tmp_path: Path) -> None:
    data = tmp_path / "data"
    # a server of its own: a second one is started on its data folder
    with ServerProcess(data, workers=1) as srv:
        # an in-flight temporary artifact of the live server must survive the second one
        tmp = data / "artifacts" / "prt_live" / ".tmp-source.inflight"
        tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(b"half written")
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        p = subprocess.run(
            [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1",
             "--port", "0", "--data-dir", str(data), "--workers", "1"],
            env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert p.returncode != 0
        assert tmp.is_file(), "the second server swept the live server's temporary files"
        err_lines = [ln for ln in p.stderr.splitlines()
                     if ln.strip() and " INFO " not in ln]
        assert len(err_lines) == 1, p.stderr
        assert "Traceback" not in p.stderr
        assert "another visplan server" in err_lines[0]
        assert str(srv.proc.pid) in err_lines[0]  # type: ignore[union-attr]
        assert httpx.get(srv.url + "/readyz", timeout=10).status_code == 200


# ------------------------------------------------------------------ archives: zip bombs
def deflate_zeros(n_bytes: int) -> tuple[bytes, int]:
    """A raw deflate stream of ``n_bytes`` zeros, and their CRC-32, built cheaply: after a
    full flush the compressor's output for the same 1 MiB block repeats byte for byte."""
    import zlib

    block = b"\0" * (1 << 20)
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)
    again = c.compress(block) + c.flush(zlib.Z_FULL_FLUSH)
    n = n_bytes >> 20
    raw = first + again * (n - 1) + c.flush()
    crc = 0
    for _ in range(n):
        crc = zlib.crc32(block, crc)
    assert len(zlib.decompressobj(-15).decompress(raw[:len(first)])) == 1 << 20
    return raw, crc


def zip_with(members: list[tuple[str, int, bytes, int, int]]) -> bytes:
    """A zip file from (name, method, stored bytes, crc, declared uncompressed size) tuples;
    the declared sizes go into both headers as given (they may lie)."""
    import struct

    body = bytearray()
    central = bytearray()
    for name, method, data, crc, size in members:
        nb = name.encode()
        off = len(body)
        body += struct.pack("<4s5H3I2H", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc,
                            len(data), size, len(nb), 0) + nb + data
        central += struct.pack("<4s6H3I5H2I", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21, crc,
                               len(data), size, len(nb), 0, 0, 0, 0, 0, off) + nb
    end = struct.pack("<4s4H2IH", b"PK\x05\x06", 0, 0, len(members), len(members),
                      len(central), len(body), 0)
    return bytes(body + central + end)


def three_mf(model_member: tuple[str, int, bytes, int, int]) -> bytes:
    """A 3MF package whose 3D model part is ``model_member``."""
    import zlib

    rels = (b'<?xml version="1.0" encoding="UTF-8"?><Relationships xmlns="http://schemas.'
            b'openxmlformats.org/package/2006/relationships"><Relationship Target="/3D/'
            b'3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/'
            b'2013/01/3dmodel"/></Relationships>')
    return zip_with([("_rels/.rels", 0, rels, zlib.crc32(rels), len(rels)), model_member])


class RssSampler:
    """Samples the RSS of a process in a background thread; ``peak`` after ``stop``."""

    def __init__(self, pid: int) -> None:
        import threading

        self.pid, self.peak = pid, rss_bytes(pid)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, rss_bytes(self.pid))
            time.sleep(0.01)

    def stop(self) -> int:
        self._stop.set()
        self._t.join()
        return self.peak


def leftover_files(data_dir: Path) -> list[Path]:
    """Files and folders under the artifacts folder."""
    return sorted((data_dir / "artifacts").rglob("*"))


def test_real_3mf_still_uploads(http: httpx.Client) -> None:
    import trimesh

    data = trimesh.creation.box(extents=(10, 20, 30)).export(file_type="3mf")
    r = http.post("/v1/parts", params={"filename": "box.3mf"}, content=data)
    assert r.status_code == 201, r.text
    assert r.json()["triangle_count"] == 12 and r.json()["face_count"] == 6


@pytest.mark.parametrize("lie", [False, True], ids=["honest-header", "lying-header"])
def test_zip_bomb_is_413_before_memory_grows(server: ServerProcess, http: httpx.Client,
                                            lie: bool) -> None:
    """1 GiB of zeros deflated to about 1 MB, as the 3D model of a 3MF. With an honest header
    the directory gives it away; with a header claiming 1000 bytes only the streamed inflate
    does. Either way: 413 too_large, the API's memory flat, no file left behind."""
    import zipfile

    raw, crc = deflate_zeros(1 << 30)
    assert len(raw) < 2_000_000
    declared = 1000 if lie else 1 << 30
    bomb = three_mf(("3D/3dmodel.model", zipfile.ZIP_DEFLATED, raw, crc, declared))
    before = leftover_files(server.data_dir)
    assert server.proc is not None
    sampler = RssSampler(server.proc.pid)
    base = sampler.peak
    r = http.post("/v1/parts", params={"filename": "bomb.3mf"}, content=bomb)
    peak = sampler.stop()
    assert r.status_code == 413, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["kind"] == "too_large" and "zip bomb" in body["detail"], body
    assert ("inflates" in body["detail"]) == lie, body["detail"]
    assert peak - base < 50 * 1024 * 1024, (base, peak)
    assert leftover_files(server.data_dir) == before
    assert http.get("/readyz").status_code == 200


def test_parsing_runs_in_a_child_process(server: ServerProcess, http: httpx.Client) -> None:
    """An 81,920-triangle part grows a parsing process by a few hundred MB; the API process
    must stay flat while it is parsed, and /healthz keep answering."""
    import trimesh

    stl = trimesh.creation.icosphere(subdivisions=6, radius=50.0).export(file_type="stl")
    assert server.proc is not None
    sampler = RssSampler(server.proc.pid)
    base = sampler.peak
    r = http.post("/v1/parts", params={"filename": "ico6.stl", "units": "mm"}, content=stl)
    peak = sampler.stop()
    assert r.status_code == 201, r.text
    assert r.json()["triangle_count"] == 81920
    # the body (4 MB) is read and hashed in the API; the mesh is never built there
    assert peak - base < 40 * 1024 * 1024, (base, peak)
    faces = http.get(f"/v1/parts/{r.json()['id']}/faces", params={"limit": 5}).json()
    assert faces["total"] == r.json()["face_count"]


@pytest.mark.parametrize("env,reason", [({"VISPLAN_PARSE_MEMORY_MB": "64"}, ("memory", "died")),
                                        ({"VISPLAN_PARSE_TIMEOUT": "0.5"}, ("timeout",))],
                         ids=["memory-limit", "time-limit"])
def test_parse_limits_give_a_clean_413(tmp_path: Path, fig9_stl: bytes, env: dict,
                                       reason: tuple) -> None:
    import trimesh

    stl = trimesh.creation.icosphere(subdivisions=6, radius=50.0).export(file_type="stl")
    # a server of its own: small parsing limits (VISPLAN_PARSE_*)
    with ServerProcess(tmp_path / "data", workers=1, env=env) as srv, \
            httpx.Client(base_url=srv.url, timeout=120) as c:
        r = c.post("/v1/parts", params={"filename": "ico6.stl"}, content=stl)
        assert r.status_code == 413, r.text
        body = r.json()
        assert body["kind"] == "too_large" and body["reason"] in reason, body
        assert "VISPLAN_PARSE_" in body["detail"], body
        assert leftover_files(srv.data_dir) == []
        # the API and its workers are unharmed: a small part uploads and plans
        r = c.post("/v1/parts", params={"filename": "f9.stl", "units": "mm"}, content=fig9_stl)
        assert r.status_code == 201, r.text
        r = c.post("/v1/plans", json={"part_id": r.json()["id"], "target": {"face_id": 0}})
        assert r.status_code == 202, r.text
        assert wait_final(c, r.json()["id"])["status"] == "succeeded"


# ------------------------------------------------------------------ validation names the field
@pytest.mark.parametrize("target,field,says", [
    ('{"polygon": [[0,0,0],[1,0,0],[1,NaN,0]]}', "target.polygon[2][1]", "finite number"),
    ('{"polygon": [[0,0,0],[1,0,0],[1,1,0]], "holes": [[[0,0,0],[1,0,0],[1,Infinity,0]]]}',
     "target.holes[0][2][1]", "finite number"),
    ('{"polygon": [[0,0,0],[1,0,0]]}', "target.polygon", "at least 3"),
    ('{"face_id": -1}', "target.face_id", "greater than or equal to 0"),
    ('{"face": 3}', "target", "either 'face_id'"),
    ('{"face_id": 1, "polygon": [[0,0,0],[1,0,0],[1,1,0]]}', "target.polygon", "Extra inputs"),
])
def test_validation_error_names_the_field(http: httpx.Client, target: str, field: str,
                                          says: str) -> None:
    body = '{"part_id": "prt_x", "target": ' + target + "}"
    r = http.post("/v1/plans", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    problem = r.json()
    assert problem["detail"].startswith(f"Invalid {field}: "), problem["detail"]
    assert says in problem["detail"], problem["detail"]
    assert "FaceTarget" not in r.text and "PolygonTarget" not in r.text
    assert "face_target" not in r.text and "polygon_target" not in r.text
    assert problem["errors"][0]["field"] == field


# ------------------------------------------------------------------ delete, quotas, retention
@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def store_env(request: pytest.FixtureRequest) -> Iterator[dict[str, str]]:
    """Server environment for a store: SQLite in the data folder, or a fresh PostgreSQL
    schema (dropped afterwards)."""
    if request.param == "sqlite":
        yield {}
        return
    import uuid


    schema = "visplan_hard_" + uuid.uuid4().hex[:10]
    try:
        yield {"VISPLAN_DATABASE_URL": PG_URL, "VISPLAN_DATABASE_SCHEMA": schema}
    finally:
        drop_pg_schema(schema)


def artifact_dir(srv: ServerProcess, subject: str) -> Path:
    return srv.data_dir / "artifacts" / subject


def test_delete_parts_and_plans(tmp_path: Path, fig9_stl: bytes,
                                store_env: dict[str, str]) -> None:
    env = dict(store_env, VISPLAN_DEBUG_JOB_DELAY="3")
    # a server of its own: the store under test, and slowed jobs
    with ServerProcess(tmp_path / "data", workers=1, env=env) as srv, \
            httpx.Client(base_url=srv.url, timeout=60) as c:
        part = c.post("/v1/parts", params={"filename": "f9.stl", "units": "mm"},
                      content=fig9_stl).json()["id"]
        assert c.get(f"/v1/parts/{part}/mesh.glb").status_code == 200
        assert (artifact_dir(srv, part) / "source").is_file()
        plan = c.post("/v1/plans", json={"part_id": part, "target": {"face_id": 0}}).json()["id"]
        # while the plan is queued or running, neither the part nor the plan may go
        r = c.delete(f"/v1/parts/{part}")
        assert r.status_code == 409 and r.json()["kind"] == "part_in_use", r.text
        assert r.json()["plans"] == [plan]
        r = c.delete(f"/v1/plans/{plan}")
        assert r.status_code == 409 and r.json()["kind"] == "plan_active", r.text
        assert wait_final(c, plan)["status"] == "succeeded"
        assert (artifact_dir(srv, plan) / "result.json").is_file()
        # the part goes; its finished plan keeps its result
        assert c.delete(f"/v1/parts/{part}").status_code == 204
        assert not artifact_dir(srv, part).exists()
        assert c.get(f"/v1/parts/{part}").status_code == 404
        assert c.get(f"/v1/plans/{plan}/result").status_code == 200
        r = c.post("/v1/plans", json={"part_id": part, "target": {"face_id": 0}})
        assert r.status_code == 422 and r.json()["kind"] == "unknown_part"
        # then the plan, through the client
        from service.client import Client

        with Client(srv.url) as client:
            client.delete_plan(plan)
        assert not artifact_dir(srv, plan).exists()
        assert c.get(f"/v1/plans/{plan}").status_code == 404
        r = c.delete(f"/v1/plans/{plan}")
        assert r.status_code == 404 and r.json()["kind"] == "unknown_plan"
        assert c.delete(f"/v1/parts/{part}").status_code == 404


def test_quotas_answer_429_with_retry_after(tmp_path: Path, fig9_stl: bytes) -> None:
    import trimesh

    env = {"VISPLAN_API_KEYS": "k1,k2", "VISPLAN_QUOTA_PARTS": "2",
           "VISPLAN_QUOTA_BYTES": str(len(fig9_stl) + 2000), "VISPLAN_QUOTA_LIVE_JOBS": "1",
           "VISPLAN_DEBUG_JOB_DELAY": "30"}
    box = trimesh.creation.box().export(file_type="stl")  # 684 bytes
    box2 = trimesh.creation.box(extents=(1, 2, 3)).export(file_type="stl")
    cone = trimesh.creation.cone(1.0, 2.0, sections=32).export(file_type="stl")
    # a server of its own: API keys and quotas
    with ServerProcess(tmp_path / "data", workers=1, env=env) as srv:
        k1 = httpx.Client(base_url=srv.url, timeout=60, headers={"Authorization": "Bearer k1"})
        k2 = httpx.Client(base_url=srv.url, timeout=60, headers={"Authorization": "Bearer k2"})
        with k1, k2:
            f9 = k1.post("/v1/parts", params={"filename": "f9.stl"}, content=fig9_stl)
            assert f9.status_code == 201, f9.text
            # bytes: fig9 + a cone (over 2000 bytes) is past the byte quota
            assert len(cone) > 2000
            r = k1.post("/v1/parts", params={"filename": "cone.stl"}, content=cone)
            assert r.status_code == 429, r.text
            assert r.json()["quota"] == "bytes" and int(r.headers["Retry-After"]) >= 1
            assert k1.post("/v1/parts", params={"filename": "box.stl"},
                           content=box).status_code == 201
            r = k1.post("/v1/parts", params={"filename": "box2.stl"}, content=box2)
            assert r.status_code == 429 and r.json()["quota"] == "parts", r.text
            assert r.headers["content-type"].startswith("application/problem+json")
            # the same bytes again are no new part: not refused
            assert k1.post("/v1/parts", params={"filename": "box.stl"},
                           content=box).status_code == 200
            # another key has its own quota
            assert k2.post("/v1/parts", params={"filename": "box.stl"},
                           content=box).status_code == 201
            body = {"part_id": f9.json()["id"], "target": {"face_id": 0}}
            first = k1.post("/v1/plans", json=body, headers={"Idempotency-Key": "a"})
            assert first.status_code == 202
            r = k1.post("/v1/plans", json=body, headers={"Idempotency-Key": "b"})
            assert r.status_code == 429 and r.json()["quota"] == "live_jobs", r.text
            assert int(r.headers["Retry-After"]) >= 1
            # a replay of the accepted submission still answers with its job
            again = k1.post("/v1/plans", json=body, headers={"Idempotency-Key": "a"})
            assert again.status_code == 202 and again.json()["id"] == first.json()["id"]
            # a delete frees the part quota
            assert k1.post(f"/v1/plans/{first.json()['id']}/cancel").status_code == 202
            boxid = k1.post("/v1/parts", params={"filename": "box.stl"}, content=box).json()["id"]
            assert k1.delete(f"/v1/parts/{boxid}").status_code == 204
            assert k1.post("/v1/parts", params={"filename": "box2.stl"},
                           content=box2).status_code == 201


def test_retention_sweeps_old_plans_and_parts(tmp_path: Path, fig9_stl: bytes,
                                              store_env: dict[str, str]) -> None:
    keep = 4.0  # seconds
    env = dict(store_env, VISPLAN_RETENTION_DAYS=str(keep / 86400),
               VISPLAN_RETENTION_SWEEP_SECONDS="0.5")
    # a server of its own: a retention of seconds
    with ServerProcess(tmp_path / "data", workers=1, env=env) as srv, \
            httpx.Client(base_url=srv.url, timeout=60) as c:
        part = c.post("/v1/parts", params={"filename": "f9.stl", "units": "mm"},
                      content=fig9_stl).json()["id"]
        plan = c.post("/v1/plans", json={"part_id": part, "target": {"face_id": 0}}).json()["id"]
        assert wait_final(c, plan)["status"] == "succeeded"
        assert c.get(f"/v1/plans/{plan}").status_code == 200  # young enough
        assert artifact_dir(srv, plan).is_dir() and artifact_dir(srv, part).is_dir()
        deadline = time.monotonic() + 60
        # a sweep deletes the records first, then the files, then logs: a GET can answer 404
        # while the folder is still being removed (CI saw it), so all three are waited for
        while c.get(f"/v1/plans/{plan}").status_code != 404 or \
                c.get(f"/v1/parts/{part}").status_code != 404 or \
                artifact_dir(srv, plan).exists() or artifact_dir(srv, part).exists() or \
                "retention removed" not in srv.log():
            assert time.monotonic() < deadline, (
                "retention did not remove the plan and part, records and files: "
                f"{artifact_dir(srv, plan).exists()=} {artifact_dir(srv, part).exists()=}")
            time.sleep(0.25)


def test_large_polygon_is_validated_in_a_child(http: httpx.Client, fig9_stl: bytes) -> None:
    """Polygons over api.INLINE_POLYGON_VERTICES vertices are checked in a parsing child:
    the answer is the same problem as for a small one."""
    import numpy as np

    from service.api import INLINE_POLYGON_VERTICES

    part = http.post("/v1/parts", params={"filename": "f9.stl", "units": "mm"},
                     content=fig9_stl).json()["id"]
    n = 4 * INLINE_POLYGON_VERTICES
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.c_[5 + 2 * np.cos(t), 5 + 2 * np.sin(t), np.full(n, 10.0)]
    bent = ring.copy()
    bent[n // 2, 2] += 1.0
    r = http.post("/v1/plans", json={"part_id": part, "target": {"polygon": bent.tolist()}})
    assert r.status_code == 422, r.text
    assert r.json()["kind"] == "non_planar" and r.json()["detail"].startswith("Invalid target")
    r = http.post("/v1/plans", json={"part_id": part, "target": {"polygon": ring.tolist()},
                                     "workspace": {"min": [1, 1, 1], "max": [0, 2, 2]}})
    assert r.status_code == 422 and r.json()["type"].endswith("invalid-workspace"), r.text
    r = http.post("/v1/plans", json={"part_id": part, "target": {"polygon": ring.tolist()}})
    assert r.status_code == 202, r.text
    assert http.post(f"/v1/plans/{r.json()['id']}/cancel").status_code == 202


def test_metrics_key_guards_metrics(tmp_path: Path) -> None:
    env = {"VISPLAN_METRICS_KEY": "scrape-me", "VISPLAN_API_KEYS": "user-key"}
    # a server of its own: API keys and a metrics key
    with ServerProcess(tmp_path / "data", workers=1, env=env) as srv:
        r = httpx.get(srv.url + "/metrics", timeout=10)
        assert r.status_code == 401 and r.json()["kind"] == "missing_api_key", r.text
        assert r.headers["www-authenticate"].startswith("Bearer")
        r = httpx.get(srv.url + "/metrics", headers={"Authorization": "Bearer user-key"},
                      timeout=10)
        assert r.status_code == 401 and r.json()["kind"] == "invalid_api_key", r.text
        r = httpx.get(srv.url + "/metrics", headers={"Authorization": "Bearer scrape-me"},
                      timeout=10)
        assert r.status_code == 200 and "visplan_queue_depth" in r.text, r.text[:500]
        assert httpx.get(srv.url + "/healthz", timeout=10).status_code == 200


# ------------------------------------------------------------------ every returned field declared
def undeclared(model: object, path: str = "") -> list[str]:
    """Fields of a parsed response that its model does not declare (pydantic extras)."""
    from pydantic import BaseModel

    out: list[str] = []
    if not isinstance(model, BaseModel):
        return out
    out += [f"{path}.{k}" for k in (model.__pydantic_extra__ or {})]
    for name in type(model).model_fields:
        value = getattr(model, name)
        for item in value if isinstance(value, list) else [value]:
            out += undeclared(item, f"{path}.{name}")
    return out


def test_every_returned_field_is_declared(http: httpx.Client, fig9_stl: bytes) -> None:
    from service.models import PlanResult, RobotList, RobotProgram

    part = http.post("/v1/parts", params={"filename": "f9.stl", "units": "mm"},
                     content=fig9_stl).json()["id"]
    faces = http.get(f"/v1/parts/{part}/faces", params={"limit": 1000}).json()["items"]
    top = max(faces, key=lambda f: (f["normal"][2] > 0.99, f["centroid"][2], -f["area"]))
    plans = {}
    for name, extra in (("plain", {}), ("pruned", {"prune_depth": 1}),
                        ("viewpoints", {"viewpoints": True})):
        r = http.post("/v1/plans", json={"part_id": part, "target": {"face_id": top["id"]},
                                         **extra})
        assert r.status_code == 202, r.text
        plans[name] = r.json()["id"]
    for name, plan in plans.items():
        assert wait_final(http, plan)["status"] == "succeeded", name
        res = PlanResult.model_validate(http.get(f"/v1/plans/{plan}/result").json())
        assert undeclared(res) == [], name
        assert res.summary.stats is not None and res.stats.timings_s
    program = http.get(f"/v1/plans/{plans['viewpoints']}/robot-program")
    assert program.status_code == 200, program.text
    prog = RobotProgram.model_validate(program.json())
    assert undeclared(prog) == []
    assert any(v.reachable for v in prog.views) or all(v.error for v in prog.views)
    assert undeclared(RobotList.model_validate(http.get("/v1/robots").json())) == []
