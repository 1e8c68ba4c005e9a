"""Benchmark of the Celery executor (issue 14; not a test, it prints its figures).

On one PostgreSQL schema and a Redis of its own, with one API server
(``visplan serve --executor celery``) and one, then two ``visplan worker`` processes
(concurrency 1 each, each with its own empty data folder):

1. jobs per minute on small plans (the Figure-9 scene) with 1 and 2 workers;
2. jobs per minute on large plans (a perforated plate with the workspace reaching below it:
   no windows, hundreds of convex regions; fan-out off) with 1 and 2 workers;
3. the plan time of one large plan fanned out (``VISPLAN_FAN_OUT_REGIONS``) with 1 and 2
   workers, against the same plan in this process (``planner.plan_visibility``, the local
   executor's call) as the baseline of the same run; the volumes must agree to 1e-9.

The plate size and the counts vary with ``--plate`` / ``--small`` / ``--large``. The 2-worker
figures are also printed as ratios to the 1-worker ones (the baseline of this run). On a
machine with fewer cores than workers + API + PostgreSQL the ratio stays below 2.

    python benchmarks/bench_scaleout.py [--small 20] [--large 4] [--plate 10]

Measured (2 cores, otherwise quiet; the API, PostgreSQL and Redis on the same cores): small
plans 548 -> 785 jobs/min (1 -> 2 workers, 1.43x), large plans 38.1 -> 53.8 jobs/min (1.41x);
the fanned-out large plan (468 regions) 4.57 s with 1 worker, 4.06 s with 2, against 1.64 s
in this process: at this size the kd-tree union and the second run of the faces and regions
stage cost more than the second worker gives back (hence the default threshold of 600).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import sqlalchemy as sa

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import planner  # noqa: E402
import planner.scenes  # noqa: E402
from service.testing import RedisServer, ServerProcess, WorkerProcess  # noqa: E402

PG_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def figure9_body(http: httpx.Client) -> dict[str, Any]:
    part, target, ws = planner.scenes.figure9()
    r = http.post("/v1/parts?filename=f9.stl&units=mm", content=bytes(part.mesh.export(file_type="stl")))
    r.raise_for_status()
    return {"part_id": r.json()["id"], "target": {"polygon": target.polygon.tolist()},
            "workspace": {"min": ws.lo.tolist(), "max": ws.hi.tolist()}}


def plate_scene(n: int) -> tuple[Any, Any, list[float], list[float]]:
    """The plate, its target below one hole, and a workspace reaching below the plate."""
    mesh = planner.scenes.perforated_plate(n)
    part = planner.load_part(bytes(mesh.export(file_type="stl")), file_type="stl", units="mm")
    target, _ = planner.scenes.held_over_target(part, drop=3.0)
    b = part.bounds
    ext = float(np.ptp(b, axis=0).max())
    lo = [b[0][0] - 0.3 * ext, b[0][1] - 0.3 * ext, float(target.polygon[:, 2].min()) + 0.5]
    hi = [b[1][0] + 0.3 * ext, b[1][1] + 0.3 * ext, b[1][2] + 0.5 * ext]
    return mesh, target, lo, hi


def plate_body(http: httpx.Client, n: int) -> dict[str, Any]:
    mesh, target, lo, hi = plate_scene(n)
    r = http.post("/v1/parts?filename=plate.stl&units=mm", content=bytes(mesh.export(file_type="stl")))
    r.raise_for_status()
    return {"part_id": r.json()["id"], "target": {"polygon": target.polygon.tolist()},
            "workspace": {"min": lo, "max": hi}}


def run_jobs(http: httpx.Client, body: dict[str, Any], n: int) -> tuple[float, list[str]]:
    """Submit ``n`` jobs, wait for all; (seconds from first submit to last success, ids)."""
    t0 = time.perf_counter()
    ids = [http.post("/v1/plans", json=body).json()["id"] for _ in range(n)]
    for plan_id in ids:
        while (st := http.get(f"/v1/plans/{plan_id}").json())["status"] not in ("succeeded", "failed", "canceled"):
            time.sleep(0.05)
        if st["status"] != "succeeded":
            raise SystemExit(f"plan {plan_id} {st['status']}: {st.get('error')}")
    return time.perf_counter() - t0, ids


class Cluster:
    """One API server and up to two workers with the given environment."""

    def __init__(self, root: Path, redis: RedisServer, env: dict[str, str]) -> None:
        self.schema = "visplan_bench_" + uuid.uuid4().hex[:8]
        self.env = {"VISPLAN_EXECUTOR": "celery", "VISPLAN_BROKER_URL": redis.url,
                    "VISPLAN_DATABASE_URL": PG_URL, "VISPLAN_DATABASE_SCHEMA": self.schema,
                    "VISPLAN_LOG_LEVEL": "WARNING", **env}
        self.api = ServerProcess(root / f"api-{self.schema}", env=self.env).start(timeout=120)
        self.workers: list[WorkerProcess] = []
        self.root = root
        self.http = httpx.Client(base_url=self.api.url, timeout=120)

    def scale(self, n: int) -> None:
        while len(self.workers) < n:
            k = len(self.workers)
            self.workers.append(WorkerProcess(self.root / f"w{k}-{self.schema}", env=self.env,
                                              name=f"b{k}").start(timeout=120))
        deadline = time.monotonic() + 60
        while f"{n} worker(s) answer" not in self.http.get("/readyz").json()["checks"]["executor"]:
            if time.monotonic() > deadline:
                raise SystemExit(f"{n} workers never answered")
            time.sleep(0.5)

    def close(self) -> None:
        self.http.close()
        for w in self.workers:
            w.stop()
        self.api.stop()
        engine = sa.create_engine(PG_URL)
        with engine.begin() as c:
            c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{self.schema}" CASCADE'))
        engine.dispose()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", type=int, default=20, help="small plans per run")
    ap.add_argument("--large", type=int, default=4, help="large plans per run")
    ap.add_argument("--plate", type=int, default=10, help="holes per side of the large plans' plate")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        redis = RedisServer(root / "redis").start()
        try:
            print(f"# {args.small} small plans (Figure 9), {args.large} large plans (plate {args.plate}x{args.plate})")
            rates: dict[tuple[str, int], float] = {}
            c = Cluster(root, redis, {"VISPLAN_FAN_OUT_REGIONS": "0"})
            try:
                small, large = figure9_body(c.http), plate_body(c.http, args.plate)
                for n in (1, 2):
                    c.scale(n)
                    run_jobs(c.http, small, 2)  # warm both workers
                    for label, body, count in (("small", small, args.small), ("large", large, args.large)):
                        secs, _ = run_jobs(c.http, body, count)
                        rates[label, n] = 60 * count / secs
                        print(f"{label:5s} plans, {n} worker(s): {rates[label, n]:8.1f} jobs/min "
                              f"({count} in {secs:.1f} s)")
            finally:
                c.close()
            for label in ("small", "large"):
                print(f"{label:5s} plans: 2 workers / 1 worker = {rates[label, 2] / rates[label, 1]:.2f}")

            mesh, target, lo, hi = plate_scene(args.plate)
            part = planner.load_part(bytes(mesh.export(file_type="stl")), file_type="stl", units="mm")
            t0 = time.perf_counter()
            local = planner.plan_visibility(part, planner.Target.from_polygon(target.polygon),
                                            workspace=planner.Workspace(np.array(lo), np.array(hi)))
            t_local = time.perf_counter() - t0
            print(f"large plan in this process (local executor's call): {t_local:.2f} s, "
                  f"{local.stats['convex_regions']} convex regions")
            c = Cluster(root, redis, {"VISPLAN_FAN_OUT_REGIONS": "50"})
            try:
                body = plate_body(c.http, args.plate)
                for n in (1, 2):
                    c.scale(n)
                    run_jobs(c.http, figure9_body(c.http), 2)
                    secs, ids = run_jobs(c.http, body, 1)
                    st = c.http.get(f"/v1/plans/{ids[0]}/result").json()
                    vol = st["visible_region"]["volume"]
                    rel = abs(vol - local.visible_volume) / local.visible_volume
                    print(f"fanned-out large plan, {n} worker(s): {secs:.2f} s "
                          f"({secs / t_local:.2f} x the local plan), volume rel. diff {rel:.1e}")
                    if rel > 1e-9:
                        raise SystemExit("the fanned-out plan's volume differs from the local plan's")
            finally:
                c.close()
        finally:
            redis.close()


if __name__ == "__main__":
    main()
