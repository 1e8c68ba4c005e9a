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

import planner.scenes
from service.testing import ServerProcess

ROOT = Path(__file__).resolve().parent.parent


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


@pytest.fixture(scope="module")
def fig9_stl() -> bytes:
    part, _, _ = planner.scenes.figure9()
    return bytes(part.mesh.export(file_type="stl"))


def wait_final(http: httpx.Client, plan_id: str, timeout: float = 120) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = http.get(f"/v1/plans/{plan_id}").json()
        if st["status"] in ("succeeded", "failed", "canceled"):
            return st
        time.sleep(0.1)
    raise AssertionError(f"plan {plan_id} not final after {timeout} s")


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
