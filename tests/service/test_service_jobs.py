"""Jobs under faults, against a real server: progress, cancel (the worker process is stopped),
a worker SIGKILLed mid-job (retried, or failed with the reason past the limit), a job whose
input breaks in the worker, the time limit, and server crash / clean stop / restart with jobs
queued. Every job must end succeeded or failed-with-a-reason; none may stay running.

Jobs are slowed down with VISPLAN_DEBUG_JOB_DELAY (the worker waits, reporting progress,
before planning), so that they can be killed or canceled mid-way deterministically.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import time
from pathlib import Path
from typing import Iterator

import httpx
import pytest

from service.testing import ServerProcess
from tests import MESH_DIR, process_alive
from tests.service.helpers import submit, upload, wait_final

DELAY = 2.5


def db_row(data_dir: Path, plan_id: str) -> dict:
    """The job's row, read straight from the SQLite store (the source of truth)."""
    con = sqlite3.connect(data_dir / "visplan.db", timeout=30)
    try:
        con.row_factory = sqlite3.Row
        row = con.execute("SELECT * FROM visplan_jobs WHERE id = ?", (plan_id,)).fetchone()
        return dict(row)
    finally:
        con.close()


def running_count(data_dir: Path) -> int:
    con = sqlite3.connect(data_dir / "visplan.db", timeout=30)
    try:
        return con.execute("SELECT count(*) FROM visplan_jobs WHERE status = 'running'").fetchone()[0]
    finally:
        con.close()


def wait_for(pred, timeout: float = 30.0, what: str = "condition"):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def wait_running(http: httpx.Client, data_dir: Path, plan_id: str, attempt: int = 1) -> int:
    """Wait until the job runs its ``attempt`` in a worker; return the worker's pid."""
    def ok() -> int | None:
        row = db_row(data_dir, plan_id)
        if row["status"] == "running" and row["attempts"] == attempt and row["worker_pid"] \
                and row["stage"] == "debug delay":
            return int(row["worker_pid"])
        return None
    return wait_for(ok, 60, f"{plan_id} attempt {attempt} running")


@pytest.fixture(scope="module")
def slow(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of its own: every job is slowed down (VISPLAN_DEBUG_JOB_DELAY) and may be
    lost only twice, and these tests kill its workers."""
    data = tmp_path_factory.mktemp("svc-jobs") / "data"
    env = {"VISPLAN_DEBUG_JOB_DELAY": str(DELAY), "VISPLAN_MAX_ATTEMPTS": "2"}
    with ServerProcess(data, workers=1, env=env) as srv:
        yield srv


@pytest.fixture(scope="module")
def http(slow: ServerProcess) -> Iterator[httpx.Client]:
    """On ``slow``, not on the shared server."""
    with httpx.Client(base_url=slow.url, timeout=30) as c:
        yield c


def test_progress_and_cancel_stop_the_worker(slow: ServerProcess, http: httpx.Client,
                                             fig9_stl: bytes) -> None:
    part_id = upload(http, fig9_stl)
    running = submit(http, part_id)
    queued = submit(http, part_id)
    pid = wait_running(http, slow.data_dir, running)
    assert process_alive(pid)
    st = wait_for(lambda: (s := http.get(f"/v1/plans/{running}").json())["progress"]["fraction"] > 0
                  and s, 10, "progress")
    assert st["status"] == "running" and st["progress"]["stage"] == "debug delay"
    assert http.get(f"/v1/plans/{queued}").json()["status"] == "queued"

    # cancel the queued job: it never runs
    r = http.post(f"/v1/plans/{queued}/cancel")
    assert r.status_code == 202 and r.json()["status"] == "canceled"
    # cancel the running one: 202, canceled, its worker process is gone
    r = http.post(f"/v1/plans/{running}/cancel")
    assert r.status_code == 202 and r.json()["status"] == "canceled"
    wait_for(lambda: not process_alive(pid), 10, f"worker {pid} to be stopped")
    again = http.post(f"/v1/plans/{running}/cancel")
    assert again.status_code == 202 and again.json()["status"] == "canceled"
    assert db_row(slow.data_dir, queued)["attempts"] == 0

    # a new worker takes the next job
    nxt = submit(http, part_id)
    assert wait_final(http, nxt)["status"] == "succeeded"
    assert http.get(f"/v1/plans/{running}").json()["status"] == "canceled"
    # canceling a finished job is a conflict, not a silent success
    r = http.post(f"/v1/plans/{nxt}/cancel")
    assert r.status_code == 409 and r.headers["content-type"].startswith("application/problem+json")


def test_sigkilled_worker_is_retried(slow: ServerProcess, http: httpx.Client,
                                     fig9_stl: bytes) -> None:
    part_id = upload(http, fig9_stl)
    plan = submit(http, part_id, face_id=1)
    pid = wait_running(http, slow.data_dir, plan, attempt=1)
    os.kill(pid, signal.SIGKILL)
    pid2 = wait_running(http, slow.data_dir, plan, attempt=2)
    assert pid2 != pid
    st = wait_final(http, plan)
    assert st["status"] == "succeeded", st
    assert st["attempts"] == 2
    assert any("SIGKILL" in n for n in st["notes"]), st["notes"]
    metrics = http.get("/metrics").text
    assert 'visplan_worker_losses_total{reason="SIGKILL"}' in metrics


def test_worker_killed_every_attempt_fails_with_reason(slow: ServerProcess, http: httpx.Client,
                                                       fig9_stl: bytes) -> None:
    part_id = upload(http, fig9_stl)
    plan = submit(http, part_id, face_id=2)
    for attempt in (1, 2):  # VISPLAN_MAX_ATTEMPTS=2
        os.kill(wait_running(http, slow.data_dir, plan, attempt=attempt), signal.SIGKILL)
    st = wait_final(http, plan)
    assert st["status"] == "failed"
    assert st["error"]["kind"] == "worker_lost"
    assert "SIGKILL" in st["error"]["message"] and "2" in st["error"]["message"]
    assert running_count(slow.data_dir) == 0 or db_row(slow.data_dir, plan)["status"] == "failed"


def test_input_broken_in_worker_fails_job_not_worker(slow: ServerProcess, http: httpx.Client,
                                                     fig9_stl: bytes) -> None:
    # a part whose stored file vanished after the API validated the request
    part_id = upload(http, fig9_stl)
    other = (MESH_DIR / "round.stl").read_bytes()
    victim = upload(http, other, name="round.stl")
    (slow.data_dir / "artifacts" / victim / "source").unlink()
    plan = submit(http, victim)
    st = wait_final(http, plan)
    assert st["status"] == "failed" and st["attempts"] == 1
    assert "missing" in st["error"]["message"] and st["error"]["kind"] == "missing"
    # the same worker goes on with the next job
    ok = submit(http, part_id, face_id=3)
    assert wait_final(http, ok)["status"] == "succeeded"


def test_server_crash_restart_and_clean_stop(tmp_path: Path, fig9_stl: bytes) -> None:
    # servers of its own: crashed, restarted and stopped on one data folder
    data = tmp_path / "data"
    srv = ServerProcess(data, workers=1, env={"VISPLAN_DEBUG_JOB_DELAY": "3"}).start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as http:
            # a second server on the same data folder refuses to start
            with pytest.raises(RuntimeError, match="another visplan server"):
                ServerProcess(data, workers=1).start(timeout=30)
            part_id = upload(http, fig9_stl)
            plans = [submit(http, part_id, face_id=i) for i in range(3)]
            pid = wait_running(http, data, plans[0])
    finally:
        srv.kill()  # a crash: SIGKILL, no shutdown code runs
    wait_for(lambda: not process_alive(pid), 10, "the orphaned worker to die with its server")
    assert db_row(data, plans[0])["status"] == "running"  # as the crash left it

    srv = ServerProcess(data, workers=1, env={"VISPLAN_DEBUG_JOB_DELAY": "1"}).start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as http:
            finals = [wait_final(http, p) for p in plans]
            assert [f["status"] for f in finals] == ["succeeded"] * 3, finals
            assert finals[0]["attempts"] == 2
            assert any("server stopped" in n for n in finals[0]["notes"])
            # clean stop (SIGTERM) with a job running and one queued: both go back to the
            # queue without counting as lost
            more = [submit(http, part_id, face_id=i) for i in (4, 5)]
            wait_running(http, data, more[0])
    finally:
        # uvicorn re-raises SIGTERM after its clean shutdown, so the exit is 0 or -SIGTERM
        assert srv.stop() in (0, -signal.SIGTERM)
    assert "re-queued at shutdown" in srv.log()
    assert running_count(data) == 0
    assert db_row(data, more[0])["lost_attempts"] == 0

    # the delay (6 s) outlasts the time limit and its grace (1 + 2 s: Settings.kill_after),
    # and the planner's budget is not checked during it: the jobs are killed
    srv = ServerProcess(data, workers=1, env={"VISPLAN_DEBUG_JOB_DELAY": "6",
                                              "VISPLAN_JOB_TIMEOUT": "1"}).start()
    try:
        with httpx.Client(base_url=srv.url, timeout=30) as http:
            finals = [wait_final(http, p) for p in more]
            # the time limit (1 s, killed at 3 s) is shorter than the delay: both fail with it
            for f in finals:
                assert f["status"] == "failed" and f["error"]["kind"] == "timeout", f
                assert "time limit" in f["error"]["message"]
            statuses = {p["status"] for p in http.get("/v1/plans?limit=200").json()["items"]}
            assert statuses <= {"succeeded", "failed"}
    finally:
        srv.stop()
    assert running_count(data) == 0


def test_plan_past_its_time_budget_fails_too_complex_with_the_stage(tmp_path: Path) -> None:
    """A real plan longer than the job's time limit: the planner stops itself at 95 % of it
    (the budget the worker gives it) and the job fails ``too_complex`` naming the stage, so
    the user learns why; the worker is not killed and the next small job succeeds."""
    import numpy as np

    import planner
    import planner.scenes

    # 400 holes, the workspace below the plate (no windows): 1,944 convex regions, 36 s here;
    # its top moved 0.02 across, so that its walls lean and it is no right prism (whose 1,200
    # convex prisms take a few seconds: planner.prisms)
    mesh = planner.scenes.perforated_plate(20)
    moved = np.array(mesh.vertices)
    moved[moved[:, 2] > 2.1, 0] += 0.02
    mesh.vertices = moved
    part = planner.load_part(bytes(mesh.export(file_type="stl")), file_type="stl", units="mm")
    target, _ = planner.scenes.held_over_target(part, drop=3.0)
    b = part.bounds
    ext = float(np.ptp(b, axis=0).max())
    ws = {"min": [b[0][0] - 0.3 * ext, b[0][1] - 0.3 * ext, float(target.polygon[:, 2].min()) + 0.5],
          "max": [b[1][0] + 0.3 * ext, b[1][1] + 0.3 * ext, b[1][2] + 0.5 * ext]}
    # a 4 s limit: the budget (3.8 s less the 1.3 s the worker takes to read the part here)
    # runs out in the culling rounds' unions, which check it before each region's solid and
    # each group's union (at most 0.8 s apart here); the kill would come at 6 s. With a 1 s
    # limit (kill at 3 s) a loaded CI machine killed the job before the planner's first check
    with ServerProcess(tmp_path / "data", workers=1, env={"VISPLAN_JOB_TIMEOUT": "4"}) as srv, \
            httpx.Client(base_url=srv.url, timeout=30) as http:
        plate = upload(http, bytes(mesh.export(file_type="stl")), name="plate.stl")
        r = http.post("/v1/plans", json={"part_id": plate, "target": {"polygon": target.polygon.tolist()},
                                         "workspace": ws})
        assert r.status_code == 202, r.text
        st = wait_final(http, r.json()["id"], timeout=60)
        assert st["status"] == "failed" and st["error"]["kind"] == "too_complex", st
        assert "time budget" in st["error"]["message"] and " during the " in st["error"]["message"], st["error"]
        assert st["attempts"] == 1 and not st["notes"], st  # stopped by itself, not killed
        small = submit(http, upload(http), face_id=0)
        assert wait_final(http, small)["status"] == "succeeded"
        assert "killing worker" not in srv.log()
