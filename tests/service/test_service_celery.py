"""The Celery executor (issue 14, service/distributed.py) with real processes on loopback.

Each cluster is two ``visplan serve --executor celery`` API servers and two ``visplan
worker`` processes, every one with its own empty data folder, on one PostgreSQL schema and
one broker: Redis (a ``redis-server`` of the test's own, so that it can be restarted without
disturbing anything else on the machine) or RabbitMQ (the machine's, in a virtual host of
the test's own). Every test runs against both brokers.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Iterator

import httpx
import numpy as np
import pytest
import sqlalchemy as sa
import trimesh

import planner
import planner.scenes
from service.config import Settings
from service.testing import RedisServer, ServerProcess, WorkerProcess
from tests import oracle
from tests.planner.test_planner_vs_oracle import check_plan_against_oracle
from tests.service.helpers import FINAL, PG_URL, drop_pg_schema, figure9_stl, upload

pytestmark = [pytest.mark.postgres, pytest.mark.slow]


# ------------------------------------------------------------------ brokers
class RabbitBroker:
    """The machine's RabbitMQ (127.0.0.1:5672), in a virtual host made for the test.
    A restart stops and starts the RabbitMQ application (durable queues and persistent
    messages survive it, as they do a server restart)."""

    def __init__(self) -> None:
        self.vhost = "visplan-test-" + uuid.uuid4().hex[:8]
        self.url = f"amqp://guest:guest@127.0.0.1:5672/{self.vhost}"

    @staticmethod
    def _ctl(*args: str) -> None:
        subprocess.run(["rabbitmqctl", "-q", *args], check=True, capture_output=True, timeout=120)

    def start(self) -> None:
        self._ctl("add_vhost", self.vhost)
        self._ctl("set_permissions", "-p", self.vhost, "guest", ".*", ".*", ".*")

    def restart(self) -> None:
        self._ctl("stop_app")
        self._ctl("start_app")
        self._ctl("await_startup")

    def stop(self) -> None:
        self._ctl("stop_app")

    def close(self) -> None:
        subprocess.run(["rabbitmqctl", "-q", "start_app"], capture_output=True, timeout=120)
        subprocess.run(["rabbitmqctl", "-q", "delete_vhost", self.vhost], capture_output=True,
                       timeout=120)


# ------------------------------------------------------------------ the cluster
class Cluster:
    """Two API servers and two workers on one store and one broker (see the module doc)."""

    def __init__(self, root: Path, broker: RedisServer | RabbitBroker, env: dict[str, str]) -> None:
        self.root = root
        self.broker = broker
        self.schema = "visplan_cel_" + uuid.uuid4().hex[:10]
        self.env = {"VISPLAN_EXECUTOR": "celery", "VISPLAN_BROKER_URL": broker.url,
                    "VISPLAN_DATABASE_URL": PG_URL, "VISPLAN_DATABASE_SCHEMA": self.schema,
                    "VISPLAN_HEARTBEAT_SECONDS": "0.5", "VISPLAN_LEASE_HEARTBEATS": "8",
                    "VISPLAN_LOG_LEVEL": "INFO", **env}
        self.apis = [ServerProcess(root / f"api{i}", env=self.env) for i in range(2)]
        self.workers = [WorkerProcess(root / f"worker{i}", env=self.env, name=f"w{i}")
                        for i in range(2)]
        self.http = [httpx.Client(base_url=a.url, timeout=60) for a in self.apis]

    def start(self) -> "Cluster":
        self.broker.start()
        # the first API server migrates the schema; the rest start at once after it
        self.apis[0].start(timeout=120)
        with ThreadPoolExecutor(3) as pool:
            list(pool.map(lambda p: p.start(timeout=120), [self.apis[1], *self.workers]))
        self.wait_workers(2)
        return self

    def wait_workers(self, n: int, timeout: float = 60) -> None:
        """Until /readyz of the first server counts ``n`` workers."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            r = self.http[0].get("/readyz")
            if r.status_code == 200 and f"{n} worker(s) answer" in r.json()["checks"]["executor"]:
                return
            time.sleep(0.5)
        raise AssertionError(f"{n} workers never answered: {r.text}")

    def close(self) -> None:
        for h in self.http:
            h.close()
        for p in [*self.workers, *self.apis]:
            try:
                p.stop(timeout=20)
            except Exception:
                p.kill()
        self.broker.close()
        drop_pg_schema(self.schema)

    def rows(self) -> dict[str, Any]:
        """The job table as the store holds it: id -> (status, attempts, lost, worker)."""
        engine = sa.create_engine(PG_URL)
        with engine.connect() as c:
            q = sa.text(f'SELECT id, status, attempts, lost_attempts, worker FROM '
                        f'"{self.schema}".visplan_jobs')
            out = {r.id: r for r in c.execute(q)}
        engine.dispose()
        return out

    def log(self) -> str:
        return "\n".join(f"--- {p.log_path.name}\n{p.log()[-4000:]}" for p in [*self.apis, *self.workers])


def _broker(kind: str, root: Path) -> RedisServer | RabbitBroker:
    return RedisServer(root / "redis") if kind == "redis" else RabbitBroker()


@pytest.fixture(scope="module", params=["redis", "rabbitmq"])
def cluster(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """A cluster whose jobs plan at once; plans of 50 regions and more fan out."""
    root = tmp_path_factory.mktemp(f"celery-{request.param}")
    c = Cluster(root, _broker(request.param, root), {"VISPLAN_FAN_OUT_REGIONS": "50"})
    try:
        yield c.start()
    finally:
        c.close()


@pytest.fixture(scope="module", params=["redis", "rabbitmq"])
def slow_cluster(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """A cluster whose every job first waits 4 s (fault injection), with a 3 s lease and
    two attempts a job may lose."""
    root = tmp_path_factory.mktemp(f"celery-slow-{request.param}")
    c = Cluster(root, _broker(request.param, root),
                {"VISPLAN_DEBUG_JOB_DELAY": "4", "VISPLAN_LEASE_HEARTBEATS": "6",
                 "VISPLAN_MAX_ATTEMPTS": "2"})
    try:
        yield c.start()
    finally:
        c.close()


# ------------------------------------------------------------------ helpers
def upload_figure9(http: httpx.Client) -> tuple[str, dict[str, Any]]:
    """Upload the Figure-9 part; (its id, a plan body for its target polygon)."""
    _, target, ws = planner.scenes.figure9()
    pid = upload(http, figure9_stl())
    return pid, {"part_id": pid, "target": {"polygon": target.polygon.tolist()},
                 "workspace": {"min": ws.lo.tolist(), "max": ws.hi.tolist()}}


def wait_final(http: httpx.Client, plan_id: str, timeout: float = 120, stages: list[str] | None = None
               ) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        st = http.get(f"/v1/plans/{plan_id}").json()
        if stages is not None:
            stages.append(st["progress"]["stage"])
        if st["status"] in FINAL:
            return st
        assert time.monotonic() < deadline, f"plan {plan_id} still {st['status']} after {timeout} s"
        time.sleep(0.05 if stages is not None else 0.2)


def wait_status(http: httpx.Client, plan_id: str, status: str, timeout: float = 60) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while (st := http.get(f"/v1/plans/{plan_id}").json())["status"] != status:
        assert time.monotonic() < deadline, st
        time.sleep(0.05)
    return st


def worker_running(c: Cluster, plan_id: str) -> WorkerProcess:
    """The worker whose pool process runs the plan (from the job's ``worker``: host:pid)."""
    worker = c.rows()[plan_id].worker
    pid = int(worker.rsplit(":", 1)[1])
    owners = [w for w in c.workers if pid in w.pool_pids()]
    assert len(owners) == 1, (worker, [w.pool_pids() for w in c.workers])
    return owners[0]


# ------------------------------------------------------------------ settings
def test_celery_settings_need_a_broker_and_a_shared_store() -> None:
    with pytest.raises(ValueError, match="VISPLAN_BROKER_URL"):
        Settings.from_env({"VISPLAN_EXECUTOR": "celery",
                           "VISPLAN_DATABASE_URL": PG_URL}).check_distributed()
    with pytest.raises(ValueError, match="VISPLAN_DATABASE_URL=postgresql"):
        Settings.from_env({"VISPLAN_EXECUTOR": "celery",
                           "VISPLAN_BROKER_URL": "redis://127.0.0.1:6379/0"}).check_distributed()
    with pytest.raises(ValueError, match="VISPLAN_EXECUTOR"):
        Settings.from_env({"VISPLAN_EXECUTOR": "kubernetes"})
    s = Settings.from_env({"VISPLAN_EXECUTOR": "celery", "VISPLAN_DATABASE_URL": PG_URL,
                           "VISPLAN_BROKER_URL": "amqp://guest:guest@127.0.0.1:5672//"})
    s.check_distributed()
    # no shared disk by default; the result backend falls back to the job store's database
    assert s.artifact_store == "database" and s.result_backend == "db+" + s.database_url
    assert Settings.from_env({}).artifact_store == "files"


def test_jobs_and_pieces_go_to_one_queue_each() -> None:
    """Each message reaches exactly one queue: the two queues are bound by their own exchange
    and routing key (bound alike, both would get every message, and a piece would run twice)."""
    from service.distributed import JOB_QUEUE, MERGE_TASK, PIECE_QUEUE, PIECE_TASK, RUN_TASK, celery_app

    app = celery_app(Settings.from_env({"VISPLAN_EXECUTOR": "celery", "VISPLAN_DATABASE_URL": PG_URL,
                                        "VISPLAN_BROKER_URL": "redis://127.0.0.1:6379/0"}))
    queues = app.amqp.queues
    assert set(queues) == {JOB_QUEUE, PIECE_QUEUE}
    keys = {(q.exchange.name, q.routing_key) for q in queues.values()}
    assert len(keys) == 2
    routes = {task: app.amqp.router.route({}, task)["queue"].name
              for task in (RUN_TASK, PIECE_TASK, MERGE_TASK)}
    assert routes == {RUN_TASK: JOB_QUEUE, PIECE_TASK: PIECE_QUEUE, MERGE_TASK: PIECE_QUEUE}
    assert app.conf.task_acks_late and app.conf.task_reject_on_worker_lost
    assert app.conf.worker_prefetch_multiplier == 1


def test_worker_refuses_to_start_without_a_broker(tmp_path: Path) -> None:
    r = subprocess.run(["visplan", "worker", "--data-dir", str(tmp_path)], capture_output=True,
                       text=True, timeout=60, env={"PATH": os.environ["PATH"],
                                                   "VISPLAN_DATABASE_URL": PG_URL})
    assert r.returncode == 2
    assert r.stderr.strip().startswith("visplan worker: VISPLAN_EXECUTOR=celery needs VISPLAN_BROKER_URL")
    assert "Traceback" not in r.stderr


# ------------------------------------------------------------------ the cluster at work
def test_twenty_jobs_across_two_servers_each_succeed_once(cluster: Cluster) -> None:
    a, b = cluster.http
    pid, body = upload_figure9(a)
    # the part went to server a's folder; server b, whose folder is empty, serves it
    mesh_a, mesh_b = a.get(f"/v1/parts/{pid}/mesh.glb"), b.get(f"/v1/parts/{pid}/mesh.glb")
    assert mesh_b.status_code == 200 and mesh_b.content == mesh_a.content
    ids = []
    for k in range(20):
        r = cluster.http[k % 2].post("/v1/plans", json=body)
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    for k, plan_id in enumerate(ids):
        st = wait_final(cluster.http[(k + 1) % 2], plan_id)
        assert st["status"] == "succeeded", (st, cluster.log())
    rows = cluster.rows()
    assert all(rows[i].attempts == 1 and rows[i].lost_attempts == 0 for i in ids), rows
    # and each message was delivered once: no worker dropped a duplicate
    assert sum(w.log().count("'not queued'") for w in cluster.workers) == 0
    # both workers took jobs (the pool pids differ per worker host)
    hosts = {rows[i].worker.rsplit(":", 1)[1] for i in ids}
    assert len(hosts) >= 2, hosts
    digests = set()
    for plan_id in ids[:6]:
        for h in cluster.http:
            res, glb = h.get(f"/v1/plans/{plan_id}/result"), h.get(f"/v1/plans/{plan_id}/regions.glb")
            assert res.status_code == 200 and glb.status_code == 200
            assert len(res.json()["visible_region"]["components"]) == 2
            digests.add((plan_id, hashlib.sha256(glb.content).hexdigest()))
    assert len(digests) == 6  # each plan's GLB is the same bytes on both servers
    # nothing of a plan's artifacts was written to a server's own folder but the cache
    assert not list((cluster.root / "worker0").glob("*.db"))


def test_coverage_runs_on_the_celery_workers(cluster: Cluster) -> None:
    """A coverage (issue 17) is a job of the same table: the Celery workers run it through
    JobRunner.run unchanged, and either server answers its result, GLB and tour program."""
    a, b = cluster.http
    pid, body = upload_figure9(a)
    wall = [[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]
    r = a.post("/v1/coverages", json={"part_id": pid, "workspace": body["workspace"],
                                      "targets": [body["target"], {"polygon": wall}]})
    assert r.status_code == 202, r.text
    cid = r.json()["id"]
    deadline = time.monotonic() + 120
    while (st := b.get(f"/v1/coverages/{cid}").json())["status"] not in FINAL:
        assert time.monotonic() < deadline, st
        time.sleep(0.2)
    assert st["status"] == "succeeded", (st, cluster.log())
    row = cluster.rows()[cid]
    assert row.attempts == 1 and row.lost_attempts == 0 and row.worker
    results = [h.get(f"/v1/coverages/{cid}/result").json() for h in cluster.http]
    assert results[0] == results[1] and results[0]["status"] == "optimal"
    assert {j for v in results[0]["views"] for j in v["targets"]} == {0, 1}
    glbs = [h.get(f"/v1/coverages/{cid}/coverage.glb").content for h in cluster.http]
    assert glbs[0] == glbs[1] and glbs[0][:4] == b"glTF"
    prog = b.get(f"/v1/coverages/{cid}/robot-program", params={"planning_scene": "false"})
    assert prog.status_code == 200, prog.text
    assert sorted(prog.json()["tour"]["order"]) == sorted(
        v["id"] for v in prog.json()["views"] if v["reachable"])


def test_fanned_out_plan_matches_the_local_plan_and_the_oracle(cluster: Cluster) -> None:
    mesh = planner.scenes.perforated_plate(6)
    part = planner.load_part(mesh)
    target, _ = planner.scenes.held_over_target(part, drop=3.0)
    b = part.bounds
    ext = float(np.ptp(b, axis=0).max())
    # a workspace that reaches below the plate's plane: no windows, the plain union, which
    # has 200 convex regions here (VISPLAN_FAN_OUT_REGIONS=50 makes it fan out)
    lo = [b[0][0] - 0.3 * ext, b[0][1] - 0.3 * ext, float(target.polygon[:, 2].min()) + 0.5]
    hi = [b[1][0] + 0.3 * ext, b[1][1] + 0.3 * ext, b[1][2] + 0.5 * ext]
    http = cluster.http[1]
    r = http.post("/v1/parts?filename=plate.stl&units=mm", content=bytes(mesh.export(file_type="stl")))
    assert r.status_code == 201, r.text
    body = {"part_id": r.json()["id"], "target": {"polygon": target.polygon.tolist()},
            "workspace": {"min": lo, "max": hi}}
    before = [w.log().count("visplan.piece[") for w in cluster.workers]
    plan_id = http.post("/v1/plans", json=body).json()["id"]
    stages: list[str] = []
    st = wait_final(http, plan_id, stages=stages)
    assert st["status"] == "succeeded", (st, cluster.log())
    assert any(s.startswith("pieces ") for s in stages), sorted(set(stages))
    pieces = [w.log().count("visplan.piece[") - n for w, n in zip(cluster.workers, before)]
    assert all(n > 0 for n in pieces), pieces  # both workers computed pieces of it
    result = cluster.http[0].get(f"/v1/plans/{plan_id}/result").json()
    local = planner.plan_visibility(load_part(mesh), planner.Target.from_polygon(target.polygon),
                                    workspace=planner.Workspace(np.array(lo), np.array(hi)))
    assert local.stats["convex_regions"] >= 50
    vol = result["visible_region"]["volume"]
    assert abs(vol - local.visible_volume) <= 1e-9 * local.visible_volume, (vol, local.visible_volume)
    # the fanned-out region itself, from its GLB, against the independent oracle
    glb = cluster.http[0].get(f"/v1/plans/{plan_id}/regions.glb").content
    region = _region_from_glb(glb, "visible_region")
    occluded = _region_from_glb(glb, "occluded_region")
    assert abs(region.volume - vol) <= 1e-6 * vol

    class Fanned:  # the plan as its GLB gives it, for the oracle check
        workspace = local.workspace
        visible_region, occluded_region = region, occluded

        @staticmethod
        def contains(pts: np.ndarray) -> np.ndarray:
            return oracle.inside_mesh(region, pts, closed=True)

    stats = check_plan_against_oracle(Fanned, [target.polygon], target.normal,
                                      np.asarray(part.mesh.triangles), [part.mesh],
                                      "fanned-out plate", np.random.default_rng(6), min_checked=500)
    assert stats["visible"] > 50 and stats["occluded"] > 50, stats
    # the pieces' inputs and outputs are gone from the store once merged
    engine = sa.create_engine(PG_URL)
    with engine.connect() as c:
        left = c.execute(sa.text(f'SELECT count(*) FROM "{cluster.schema}".visplan_blobs '
                                 f"WHERE subject = :s AND name LIKE 'a%'"), {"s": plan_id}).scalar()
    engine.dispose()
    assert left == 0


def load_part(mesh: trimesh.Trimesh) -> planner.Part:
    """The plate as the service loads it: through an STL file in millimetres."""
    return planner.load_part(bytes(mesh.export(file_type="stl")), file_type="stl", units="mm")


def _region_from_glb(glb: bytes, name: str) -> trimesh.Trimesh:
    """A region mesh of a plan GLB, back in part coordinates."""
    import io

    scene = trimesh.load(io.BytesIO(glb), file_type="glb", force="scene", process=False)
    length = int.from_bytes(glb[12:16], "little")
    doc = json.loads(glb[20:20 + length])
    to_gltf = np.array(doc["scenes"][0]["extras"]["conversion"]["part_to_gltf"])
    mesh = scene.geometry[name].copy()
    mesh.apply_transform(np.linalg.inv(to_gltf))
    return mesh


def test_metrics_show_the_broker_and_the_pieces(cluster: Cluster) -> None:
    text = cluster.http[0].get("/metrics").text
    for name in ("visplan_broker_queue_depth{queue=\"visplan.jobs\"}",
                 "visplan_broker_queue_depth{queue=\"visplan.pieces\"}", "visplan_pieces_in_flight",
                 "visplan_workers_alive", "visplan_jobs{state=\"succeeded\"}"):
        assert name in text, name
    ready = cluster.http[1].get("/readyz")
    assert ready.status_code == 200
    assert ready.json()["checks"]["executor"] == "broker ok, 2 worker(s) answer"


# ------------------------------------------------------------------ faults
def test_killed_worker_job_runs_again_on_the_other(slow_cluster: Cluster) -> None:
    c = slow_cluster
    _, body = upload_figure9(c.http[0])
    plan_id = c.http[0].post("/v1/plans", json=body).json()["id"]
    wait_status(c.http[0], plan_id, "running")
    time.sleep(0.5)  # inside the 4 s delay
    victim = worker_running(c, plan_id)
    victim.kill()  # kill -9 of the whole worker (its parent and pool): a crash of its host
    st = wait_final(c.http[1], plan_id, timeout=90)
    assert st["status"] == "succeeded", (st, c.log())
    row = c.rows()[plan_id]
    assert (row.attempts, row.lost_attempts) == (2, 1), row
    assert any("stopped sending heartbeats" in n for n in st["notes"]), st["notes"]
    text = c.http[0].get("/metrics").text + c.http[1].get("/metrics").text
    assert 'visplan_worker_losses_total{reason="heartbeat"} 1.0' in text
    victim.start()
    c.wait_workers(2)


def test_job_that_loses_every_worker_fails_worker_lost(slow_cluster: Cluster) -> None:
    """VISPLAN_MAX_ATTEMPTS=2: the job's worker is killed, then the other one's too; the job
    fails worker_lost with the reason (never stuck running, never run a third time)."""
    c = slow_cluster
    _, body = upload_figure9(c.http[0])
    plan_id = c.http[0].post("/v1/plans", json=body).json()["id"]
    killed = []
    for attempt in (1, 2):
        deadline = time.monotonic() + 60
        while (row := c.rows()[plan_id]).status != "running" or row.attempts != attempt:
            assert time.monotonic() < deadline, row
            time.sleep(0.05)
        victim = worker_running(c, plan_id)
        victim.kill()
        killed.append(victim)
    st = wait_final(c.http[1], plan_id, timeout=60)
    assert st["status"] == "failed" and st["error"]["kind"] == "worker_lost", st
    assert "stopped sending heartbeats" in st["error"]["message"]
    row = c.rows()[plan_id]
    assert (row.attempts, row.lost_attempts) == (2, 2), row
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(lambda w: w.start(timeout=120), killed))
    c.wait_workers(2)
    time.sleep(2)  # the re-delivered messages of the killed attempts are dropped at claim
    assert c.rows()[plan_id].attempts == 2


def test_canceled_job_stops_and_never_succeeds(slow_cluster: Cluster) -> None:
    c = slow_cluster
    _, body = upload_figure9(c.http[1])
    plan_id = c.http[1].post("/v1/plans", json=body).json()["id"]
    wait_status(c.http[1], plan_id, "running")
    runner = worker_running(c, plan_id)
    pool_before = set(runner.pool_pids())
    assert c.http[0].post(f"/v1/plans/{plan_id}/cancel").status_code in (200, 202)
    # the worker reads the cancel at its next heartbeat and ends its pool process
    deadline = time.monotonic() + 20
    while set(runner.pool_pids()) & pool_before:
        assert time.monotonic() < deadline, "the canceled job's process still runs"
        time.sleep(0.1)
    time.sleep(5)  # past the job's 4 s delay: it would have succeeded by now
    assert c.http[0].get(f"/v1/plans/{plan_id}").json()["status"] == "canceled"
    assert c.rows()[plan_id].attempts == 1
    # the worker goes on with the next job
    again = c.http[1].post("/v1/plans", json=body).json()["id"]
    assert wait_final(c.http[0], again)["status"] == "succeeded"


def test_broker_and_api_restart_with_jobs_queued_lose_nothing(slow_cluster: Cluster) -> None:
    c = slow_cluster
    _, body = upload_figure9(c.http[0])
    for w in c.workers:
        w.stop()
    ids = [c.http[k % 2].post("/v1/plans", json=body).json()["id"] for k in range(4)]
    time.sleep(1.5)  # dispatched to the broker
    c.broker.stop()
    deadline = time.monotonic() + 20
    while (r := c.http[0].get("/readyz")).status_code == 200:
        assert time.monotonic() < deadline, "readyz still 200 with the broker down"
        time.sleep(0.2)
    assert r.status_code == 503 and "broker" in r.json()["detail"], r.text
    c.broker.restart()  # Redis comes back empty; RabbitMQ with its durable queue
    c.apis[0].kill()  # and one API server crashes
    c.apis[0].start(timeout=120)
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(lambda w: w.start(timeout=120), c.workers))
    for plan_id in ids:
        st = wait_final(c.http[0], plan_id, timeout=120)
        assert st["status"] == "succeeded", (st, c.log())
    rows = c.rows()
    assert all(rows[i].attempts == 1 for i in ids), {i: rows[i] for i in ids}
    c.wait_workers(2)
