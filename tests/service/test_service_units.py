"""In-process checks of service pieces that a live server cannot easily provoke: a 500 is
still problem+json, the worker turns unexpected planner exceptions into failed jobs with the
type and message, progress writes are throttled, settings come from the environment, and the
API runs on any :class:`Executor` (here a fake one, as a Celery executor would plug in)."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

import planner
import planner.scenes
from service.api import create_app
from service.config import Settings
from service.executor import Executor
from service.store import FAILED, RUNNING, NewJob, SqlJobStore
from service.worker import JobRunner, StoreProgress


class FakeExecutor(Executor):
    """Records calls; runs nothing."""

    def __init__(self) -> None:
        self.started = self.stopped = False
        self.notified = 0
        self.canceled: list[str] = []

    def start(self) -> None:
        self.started = True

    def stop(self) -> None:
        self.stopped = True

    def notify(self) -> None:
        self.notified += 1

    def cancel(self, job_id: str) -> None:
        self.canceled.append(job_id)

    def health(self) -> tuple[bool, str]:
        return True, "fake"


def test_settings_from_env(tmp_path: Path) -> None:
    s = Settings.from_env({"VISPLAN_DATA_DIR": str(tmp_path), "VISPLAN_WORKERS": "3",
                           "VISPLAN_API_KEYS": " sekrit-1, sekrit-2 ,,", "VISPLAN_JOB_TIMEOUT": "12.5",
                           "VISPLAN_DATABASE_URL": "postgresql://u@h/db"})
    assert s.workers == 3 and s.api_keys == ("sekrit-1", "sekrit-2") and s.job_timeout == 12.5
    assert s.database_url == "postgresql+psycopg://u@h/db"
    assert "sekrit" not in repr(s)  # keys are not printed
    assert Settings.from_env({"VISPLAN_DATA_DIR": str(tmp_path)}).database_url == \
        f"sqlite:///{tmp_path.resolve() / 'visplan.db'}"
    with pytest.raises(ValueError, match="VISPLAN_WORKERS"):
        Settings.from_env({"VISPLAN_WORKERS": "many"})
    with pytest.raises(ValueError):
        Settings.from_env({"VISPLAN_WORKERS": "0"})
    # blank means the default; the serve command's host, port and log level are settings too
    s = Settings.from_env({"VISPLAN_WORKERS": " ", "VISPLAN_HOST": "0.0.0.0", "VISPLAN_PORT": "9001",
                           "VISPLAN_LOG_LEVEL": "debug", "VISPLAN_MAX_TRIANGLES": "0"})
    assert (s.workers, s.host, s.port, s.log_level, s.max_triangles) == (2, "0.0.0.0", 9001, "DEBUG", None)
    # only the given mapping is read, and overrides win over it
    assert Settings.from_env({"VISPLAN_WORKERS": "5"}, workers=1).workers == 1


@pytest.mark.parametrize("env, named", [
    ({"VISPLAN_WORKERS": "many"}, ["VISPLAN_WORKERS='many'"]),
    ({"VISPLAN_PORT": "70000", "VISPLAN_JOB_TIMEOUT": "-1"}, ["VISPLAN_PORT='70000'", "VISPLAN_JOB_TIMEOUT='-1'"]),
    ({"VISPLAN_LOG_LEVEL": "loud"}, ["VISPLAN_LOG_LEVEL='loud'", "INFO"]),
    ({"VISPLAN_METRICS_KEY": "sekrit", "VISPLAN_QUOTA_PARTS": "x"}, ["VISPLAN_QUOTA_PARTS='x'"]),
])
def test_bad_settings_are_one_line_naming_the_variable(env: dict[str, str], named: list[str]) -> None:
    with pytest.raises(ValueError) as err:
        Settings.from_env(env)
    line = str(err.value)
    assert "\n" not in line and line.startswith("invalid settings: ")
    for text in named:
        assert text in line
    assert "sekrit" not in line


def test_bad_settings_stop_serve_with_one_line(tmp_path: Path) -> None:
    """``visplan serve`` with invalid VISPLAN_* values exits 2 before starting anything, with
    one line on stderr that names the bad variables and their values (never a key)."""
    import os
    import subprocess
    import sys

    clean = {k: v for k, v in os.environ.items() if not k.startswith("VISPLAN_")}
    env = {"VISPLAN_WORKERS": "many", "VISPLAN_LOG_LEVEL": "loud", "VISPLAN_API_KEYS": "sekrit"}
    out = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--data-dir", str(tmp_path)],
                         env={**clean, **env}, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("visplan serve: invalid settings: "), out.stderr
    assert "VISPLAN_WORKERS='many'" in lines[0] and "VISPLAN_LOG_LEVEL='loud'" in lines[0]
    assert "sekrit" not in out.stderr
    assert not any(tmp_path.iterdir())  # nothing was started or created


def test_500_is_problem_json_and_api_uses_any_executor(tmp_path: Path) -> None:
    import asyncio

    fake = FakeExecutor()
    app = create_app(Settings(data_dir=tmp_path), executor=fake)

    @app.get("/boom")
    def boom() -> None:
        raise RuntimeError("kaput")

    async def main() -> None:
        async with app.router.lifespan_context(app):
            assert fake.started
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
                r = await c.get("/boom")
                assert r.status_code == 500
                assert r.headers["content-type"].startswith("application/problem+json")
                body = r.json()
                assert body["status"] == 500 and "RuntimeError" in body["detail"]
                assert body["error_id"] in body["detail"] and "kaput" not in body["detail"]
                part, _, _ = planner.scenes.figure9()
                up = await c.post("/v1/parts?filename=f.stl",
                                  content=bytes(part.mesh.export(file_type="stl")))
                job = await c.post("/v1/plans", json={"part_id": up.json()["id"],
                                                      "target": {"face_id": 0}})
                assert job.status_code == 202 and fake.notified == 1
                assert (await c.post(f"/v1/plans/{job.json()['id']}/cancel")).status_code == 202
                assert fake.canceled == [job.json()["id"]]
                assert (await c.get("/readyz")).json()["checks"]["executor"] == "fake"
        assert fake.stopped

    asyncio.run(main())


def test_unexpected_planner_exception_fails_the_job(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    settings = Settings(data_dir=tmp_path).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    runner = JobRunner(settings, store)
    part, _, _ = planner.scenes.figure9()
    stl = bytes(part.mesh.export(file_type="stl"))
    from service.store import PartRecord

    runner.artifacts.put("prt_f9", "source", stl, "model/stl")
    store.add_part(PartRecord(id="prt_f9", owner="", sha256="x", filename="f.stl", format="stl",
                              units="mm", size_bytes=len(stl), triangle_count=1, vertex_count=1,
                              face_count=1, bounds=[[0, 0, 0], [1, 1, 1]], watertight=True,
                              created_at=time.time()))

    def explode(*args: object, **kwargs: object) -> None:
        raise ZeroDivisionError("division by zero in a planner stage")

    monkeypatch.setattr(planner, "plan_visibility", explode)
    job, _ = store.create_job(NewJob(owner="", part_id="prt_f9", request_hash="h", request={
        "part_id": "prt_f9", "target": {"face_id": 0}, "workspace": None,
        "prune_depth": None, "occluder_part_ids": []}))
    claimed = store.claim_next("test", None)
    assert claimed is not None and claimed.status == RUNNING
    assert runner.run(job.id, 1) == FAILED
    after = store.get_job(job.id)
    assert after is not None and after.status == FAILED and after.error_kind == "internal"
    assert "ZeroDivisionError: division by zero in a planner stage" in (after.error or "")
    store.dispose()


def test_progress_is_throttled_and_monotonic(tmp_path: Path) -> None:
    class Recorder:
        def __init__(self) -> None:
            self.calls: list[tuple[float, str]] = []

        def set_progress(self, job_id: str, attempt: int, fraction: float, stage: str) -> bool:
            self.calls.append((fraction, stage))
            return True

    rec = Recorder()
    p = StoreProgress(rec, "pln_x", 1, min_interval=10.0)  # type: ignore[arg-type]
    for i in range(1000):
        p(i / 1000, "convex regions")
    p(0.5, "union")
    p(0.1, "union")  # goes backwards: ignored
    p(1.0, "difference")
    stages = [s for _, s in rec.calls]
    assert stages == ["convex regions", "union", "difference"]
    fractions = [f for f, _ in rec.calls]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(0.95)


def test_progress_writes_keep_a_gap_and_the_last_report_lands() -> None:
    """With min_gap, reports sooner than the gap after the last write (the claim, given as
    ``since``) are kept back; the newest is written when the gap is over; close() drops one
    still kept back."""
    class Recorder:
        def __init__(self) -> None:
            self.calls: list[tuple[float, str, float]] = []

        def set_progress(self, job_id: str, attempt: int, fraction: float, stage: str) -> bool:
            self.calls.append((fraction, stage, time.monotonic()))
            return True

    rec = Recorder()
    claimed = time.monotonic()
    p = StoreProgress(rec, "pln_x", 1, min_gap=0.3, since=claimed)  # type: ignore[arg-type]
    p.report(0.01, "loading part", force=True)
    p.report(0.03, "building target", force=True)
    p(0.5, "union")
    assert rec.calls == []  # within the gap after the claim
    deadline = time.monotonic() + 5
    while not rec.calls and time.monotonic() < deadline:
        time.sleep(0.01)
    assert [(f, s) for f, s, _ in rec.calls] == [(pytest.approx(0.5), "union")]
    assert rec.calls[0][2] - claimed >= 0.3 - 0.01
    p(0.9, "difference")  # within the gap after that write: kept back, then dropped
    p.close()
    time.sleep(0.5)
    assert len(rec.calls) == 1
    # without a gap, each stage is written at once (the throttle above)
    rec2 = Recorder()
    q = StoreProgress(rec2, "pln_y", 1)  # type: ignore[arg-type]
    q.report(0.01, "loading part", force=True)
    q.report(0.03, "building target", force=True)
    assert [s for _, s, _ in rec2.calls] == ["loading part", "building target"]


def test_local_executor_wakes_its_supervisor_only_for_a_free_worker(tmp_path: Path) -> None:
    """A submit wakes the supervisor only while some worker has no job (a busy worker claims
    the next queued job when it reports done); stop and cancel always wake it. Not started:
    no worker process runs."""
    from service.executor import LocalProcessExecutor

    store = SqlJobStore(f"sqlite:///{tmp_path / 'jobs.db'}")
    ex = LocalProcessExecutor(store, Settings(data_dir=tmp_path, workers=2).resolved())

    def woken() -> bool:
        try:
            return bool(ex._wake_r.recv(4096))
        except BlockingIOError:
            return False

    ex.notify()
    assert woken()
    for slot in ex._slots:
        slot.job_id = "pln_busy"
    ex.notify()
    assert not woken()
    ex.cancel("pln_busy")
    assert woken()
    ex._slots[1].job_id = None
    ex.notify()
    assert woken()
    store.dispose()


def test_a_submit_spins_for_the_writer_lock_unless_a_spin_just_failed(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The first insert attempt of a submit on the event loop polls SQLite's writer lock for
    up to _INSERT_SPIN; for _SPIN_BACKOFF after a spin that did not get it, submits yield at
    once instead (a long-held lock costs the loop one spin, not one per request)."""
    from service.api import jobs as api_jobs

    monkeypatch.setattr(api_jobs._Spin, "failed_at", float("-inf"))
    assert api_jobs._Spin.budget() == api_jobs._INSERT_SPIN > 0
    api_jobs._Spin.failed_at = time.monotonic()
    assert api_jobs._Spin.budget() == 0.0
    api_jobs._Spin.failed_at = time.monotonic() - api_jobs._SPIN_BACKOFF
    assert api_jobs._Spin.budget() == api_jobs._INSERT_SPIN


def test_a_submit_waits_out_a_short_write_without_leaving_the_event_loop(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another connection (a worker) holds SQLite's writer lock for ~1 ms: the submit gets it
    by spinning, neither yielding the event loop (a turn of the loop costs a request in a
    busy server ~50 ms) nor going to the threadpool."""
    import asyncio
    import sqlite3
    import threading

    from service.api import jobs as api_jobs
    from service.store import PLAN

    def no(what: str):  # type: ignore[no-untyped-def]
        def refuse(*a: object, **k: object) -> None:
            raise AssertionError(f"the submit {what}")
        return refuse

    monkeypatch.setattr(api_jobs._Spin, "failed_at", float("-inf"))
    monkeypatch.setattr(api_jobs.asyncio, "sleep", no("yielded the event loop"))
    monkeypatch.setattr(api_jobs, "run_in_threadpool", no("went to the threadpool"))
    store = SqlJobStore(f"sqlite:///{tmp_path / 'jobs.db'}")
    store.create_schema()
    settings = Settings(data_dir=tmp_path).resolved()
    other = sqlite3.connect(str(tmp_path / "jobs.db"), isolation_level=None,
                            check_same_thread=False)
    fake = FakeExecutor()
    for _ in range(5):
        other.execute("BEGIN IMMEDIATE")
        release = threading.Timer(0.001, other.execute, ("COMMIT",))
        release.start()
        job = asyncio.run(api_jobs.submit_job_async(
            {"part_id": "prt_x"}, "prt_x", PLAN, "o", None, lambda: None, inline=True,
            settings=settings, store=store, executor=fake))
        release.join()
        assert store.get_job(job.id) == job
    assert fake.notified == 5
    other.close()
    store.dispose()
