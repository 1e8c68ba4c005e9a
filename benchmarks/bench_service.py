"""Benchmark of the visplan service on loopback (not a test; prints its figures).

1. Latency (p50, p99) of ``POST /v1/plans`` (submit) and ``GET /v1/plans/{id}`` (status)
   under N concurrent clients (default 50), against a real ``visplan serve`` subprocess.
2. The same two loads against bare FastAPI apps (``benchmarks/bare_app.py``: async and sync
   handlers with nothing behind them, same uvicorn settings), started by this script, and the
   service's throughput as a fraction of theirs (issue 13's target: status at least 0.5 of
   the async app's, submit p99 at most 100 ms).
3. End-to-end time of a small job (the Figure-9 scene: submit, run in a worker, poll until
   succeeded) against the bare ``planner.plan_visibility`` call on the same input.

The load comes from a raw HTTP/1.1 keep-alive client (:class:`RawConnection`): with httpx
as the client the bare app measured a third of its real throughput, which flattered the
ratios.

    python benchmarks/bench_service.py [--clients 50] [--requests 10] [--workers 2]

Measured on 2 cores shared with another session's CPU-heavy tests and benchmarks (load
average 1.5-4.4), five runs each of this script, interleaved, 2026-12-15:

- before (commit 79abdc6): status 907-1,382 req/s (p99 42-86 ms), 0.26-0.36 of the bare
  async app's 3,475-4,284; submit 325-399 req/s, p50 115-145 ms, p99 249-312 ms.
- after: status 2,602-3,762 req/s (p99 19-36 ms), 0.62-0.86 of the bare app's; submit
  811-986 req/s, p50 46-53 ms, p99 62, 76, 126, 149, 177 ms. Met in two runs of five: the
  misses are clumps of ~50 requests (all those in flight) delayed 50-100 ms together on the
  server (its latency histogram), with no slow store call and no garbage collection then:
  most likely the API process waiting for a core of the shared machine.

Then (2026-12-21, quiet machine, three runs each): submit p99 was 146 ms (p50 47 ms,
905 req/s), met by none of three runs. With the workers stopped (SIGSTOP) it was 45-49 ms;
with two niceness-10 CPU burners instead of them, 62-73 ms: so beyond CPU, the workers'
store writes were in the way. Measured inside the store, a write transaction held SQLite's
writer lock 1.5-2 ms at the median and up to 25 ms (a worker at niceness 10 waiting for a
core, the supervisor thread waiting for the GIL), and a submit that found the lock taken
yielded and lost a whole turn of the event loop (~50 ms). Now the job's writes are single
autocommit statements (the lock is held inside one step), the submit's first attempt polls
the lock for up to 2 ms, and a submit wakes the supervisor only while a worker is free:
submit p99 52-58 ms (p50 44-49 ms, 966-1,098 req/s) in six runs, status 0.76-0.82 of the
bare async app's throughput. Without the last change 61-63 ms; with the single statements alone, 61 ms
but a maximum of 105-131 ms.

Before, in-process profiling put 60 % of a status request in FastAPI's solving of its six
nested dependencies and 26 % in the store read (SQLAlchemy's connection checkout and
execution context, more than the read itself); the sync submit route ran whole submissions
in 40 threads contending for the GIL, its insert waited in SQLite's busy handler (sleeps of
1, 2, 5 ... 100 ms, missing the lock the workers took in between: ten progress writes for
each 35 ms job), and two planning workers at niceness 5 doubled the submit p99 (130-160
against 70-80 ms at niceness 10, back to back).

What did it (``service/api/fastpath.py`` and the docs' "Fast paths" section): an ASGI
middleware answers ``GET /v1/plans/{id}`` and ``POST /v1/plans`` with the routes' own
functions, without FastAPI's routing and dependency solving, whenever no dependency is
overridden (the routes answer otherwise, byte for byte the same); the store reads a SQLite
file through a raw sqlite3 connection per thread; the submit inserts on the event loop when
SQLite's writer lock is free at once, every SQLite writer polls for the lock instead of
sleeping in the busy handler, and workers write progress at most every 0.2 s; workers run
at niceness 10 (5 doubled the submit p99); the server freezes its start-up objects out of
the garbage collector (a full collection of them paused every request 35 ms).
"""

from __future__ import annotations

import argparse
import asyncio
import json as _json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import planner  # noqa: E402
import planner.scenes  # noqa: E402
from service.testing import ServerProcess, free_port  # noqa: E402


def pct(values: list[float], q: float) -> float:
    """The q-th percentile (0..100) of ``values``, nearest rank."""
    s = sorted(values)
    k = max(0, min(len(s) - 1, int(round(q / 100 * len(s) + 0.5)) - 1))
    return s[k]


class RawResponse:
    """What the load's checks read of a response."""

    def __init__(self, status_code: int, body: bytes) -> None:
        self.status_code = status_code
        self.content = body

    @property
    def text(self) -> str:
        return self.content.decode(errors="replace")


class RawConnection:
    """A minimal HTTP/1.1 keep-alive client on one connection (asyncio streams): the load
    generator costs far less than httpx, so the figures measure the server, not the client.
    Only what the benchmark sends: GET, and POST with a JSON body; Content-Length bodies."""

    def __init__(self, url: str) -> None:
        host_port = url.split("://", 1)[1].rstrip("/")
        self.host, port = host_port.rsplit(":", 1)
        self.port = int(port)
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def __aenter__(self) -> "RawConnection":
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self.writer is not None:
            self.writer.close()

    async def _request(self, method: str, path: str, body: bytes = b"",
                       headers: dict[str, str] | None = None) -> RawResponse:
        assert self.reader is not None and self.writer is not None
        lines = [f"{method} {path} HTTP/1.1", f"Host: {self.host}:{self.port}"]
        if body or method == "POST":
            lines += ["Content-Type: application/json", f"Content-Length: {len(body)}"]
        lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
        self.writer.write(("\r\n".join(lines) + "\r\n\r\n").encode() + body)
        head = await self.reader.readuntil(b"\r\n\r\n")
        status = int(head.split(b" ", 2)[1])
        length = 0
        for line in head.split(b"\r\n")[1:]:
            name, _, value = line.partition(b":")
            if name.strip().lower() == b"content-length":
                length = int(value)
        return RawResponse(status, await self.reader.readexactly(length) if length else b"")

    async def get(self, path: str) -> RawResponse:
        return await self._request("GET", path)

    async def post(self, path: str, json: Any = None, headers: dict[str, str] | None = None
                   ) -> RawResponse:
        return await self._request("POST", path, _json.dumps(json).encode(), headers)


async def load(url: str, clients: int, per_client: int, make_request) -> tuple[list[float], float]:  # type: ignore[no-untyped-def]
    """Run ``clients`` concurrent clients, each sending ``per_client`` requests in a row
    (one keep-alive connection each, :class:`RawConnection`); returns the latencies (s) and
    the wall time."""
    latencies: list[float] = []

    async def one(i: int) -> None:
        async with RawConnection(url) as c:
            for j in range(per_client):
                t0 = time.perf_counter()
                r = await make_request(c, i, j)
                latencies.append(time.perf_counter() - t0)
                if r.status_code >= 400:
                    raise RuntimeError(f"{r.status_code}: {r.text[:300]}")

    t0 = time.perf_counter()
    await asyncio.gather(*(one(i) for i in range(clients)))
    return latencies, time.perf_counter() - t0


def report(name: str, lat: list[float], wall: float) -> None:
    print(f"{name:<8} n={len(lat):5d}  p50={pct(lat, 50) * 1e3:7.2f} ms  "
          f"p99={pct(lat, 99) * 1e3:7.2f} ms  max={max(lat) * 1e3:7.2f} ms  "
          f"throughput={len(lat) / wall:7.1f} req/s")


def bare_app_load(kind: str, clients: int, submits: int, statuses: int,
                  body: dict) -> tuple[tuple[list[float], float], tuple[list[float], float]]:
    """Submit and status loads against the bare app of ``kind`` in a subprocess."""
    port = free_port()
    script = Path(__file__).resolve().parent / "bare_app.py"
    proc = subprocess.Popen([sys.executable, str(script), str(port), kind])
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                httpx.get(url + "/v1/plans/pln_0", timeout=2).raise_for_status()
                break
            except httpx.HTTPError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

        async def submit(c: RawConnection, i: int, j: int) -> RawResponse:
            return await c.post("/v1/plans", json=body)

        async def status(c: RawConnection, i: int, j: int) -> RawResponse:
            return await c.get(f"/v1/plans/pln_{i}_{j}")

        return (asyncio.run(load(url, clients, submits, submit)),
                asyncio.run(load(url, clients, statuses, status)))
    finally:
        proc.terminate()
        proc.wait(10)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--requests", type=int, default=10, help="submits per client")
    ap.add_argument("--status-requests", type=int, default=40, help="status calls per client")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--e2e-runs", type=int, default=7)
    args = ap.parse_args(argv)

    part, target, ws = planner.scenes.figure9()
    stl = bytes(part.mesh.export(file_type="stl"))
    body_ws = {"min": ws.lo.tolist(), "max": ws.hi.tolist()}

    with tempfile.TemporaryDirectory() as tmp, \
            ServerProcess(Path(tmp) / "data", workers=args.workers) as srv:
        http = httpx.Client(base_url=srv.url, timeout=60)
        part_id = http.post("/v1/parts?filename=figure9.stl&units=mm", content=stl).json()["id"]
        body = {"part_id": part_id, "target": {"face_id": int(target.face_id)},
                "workspace": body_ws}
        print(f"server {srv.url}, {args.workers} worker(s); Figure-9 part {part_id}")

        # -- end-to-end on an idle server first
        http.post("/v1/plans", json=body)  # warm the worker's part cache
        time.sleep(1.0)
        e2e = []
        for _ in range(args.e2e_runs):
            t0 = time.perf_counter()
            loc = http.post("/v1/plans", json=body).headers["Location"]
            while http.get(loc).json()["status"] not in ("succeeded", "failed", "canceled"):
                time.sleep(0.005)
            e2e.append(time.perf_counter() - t0)
        bare_planner = []
        for _ in range(args.e2e_runs):
            t0 = time.perf_counter()
            planner.plan_visibility(part, target, workspace=ws)
            bare_planner.append(time.perf_counter() - t0)

        # -- latency under concurrency
        async def submit(c: RawConnection, i: int, j: int) -> RawResponse:
            return await c.post("/v1/plans", json=body, headers={"Idempotency-Key": f"b-{i}-{j}"})

        sub_lat, sub_wall = asyncio.run(load(srv.url, args.clients, args.requests, submit))
        plan_ids = [p["id"] for p in http.get("/v1/plans", params={"limit": 200}).json()["items"]]

        # drain: cancel what the submit load queued, so the workers are idle again
        queued = http.get("/v1/plans", params={"status": "queued", "limit": 200}).json()["items"]
        while queued:
            for p in queued:
                http.post(f"/v1/plans/{p['id']}/cancel")
            queued = http.get("/v1/plans", params={"status": "queued", "limit": 200}).json()["items"]
        time.sleep(1.0)
        async def status(c: RawConnection, i: int, j: int) -> RawResponse:
            return await c.get(f"/v1/plans/{plan_ids[(i + j) % len(plan_ids)]}")

        st_lat, st_wall = asyncio.run(load(srv.url, args.clients, args.status_requests, status))
        http.close()

    bare = {kind: bare_app_load(kind, args.clients, args.requests, args.status_requests, body)
            for kind in ("async", "sync")}

    print(f"\nlatency under {args.clients} concurrent clients (loopback, one keep-alive "
          f"connection each, a raw HTTP/1.1 client):")
    report("submit", sub_lat, sub_wall)
    report("status", st_lat, st_wall)
    for kind, ((b_sub, b_sub_wall), (b_st, b_st_wall)) in bare.items():
        print(f"bare FastAPI app, {kind} handlers (same load):")
        report("submit", b_sub, b_sub_wall)
        report("status", b_st, b_st_wall)
    (a_sub, a_sub_wall), (a_st, a_st_wall) = bare["async"]
    st_ratio = (len(st_lat) / st_wall) / (len(a_st) / a_st_wall)
    sub_ratio = (len(sub_lat) / sub_wall) / (len(a_sub) / a_sub_wall)
    print(f"service / bare async app throughput: status {st_ratio:.2f} (target >= 0.50), "
          f"submit {sub_ratio:.2f}; submit p99 {pct(sub_lat, 99) * 1e3:.1f} ms "
          f"(target <= 100 ms)")
    m_e2e, m_bare = statistics.median(e2e), statistics.median(bare_planner)
    print(f"\nsmall job (Figure 9), median of {args.e2e_runs}:")
    print(f"  service end to end (submit -> worker -> succeeded, 5 ms polling): {m_e2e * 1e3:8.1f} ms")
    print(f"  bare planner.plan_visibility call:                                 {m_bare * 1e3:8.1f} ms")
    print(f"  service overhead: {(m_e2e - m_bare) * 1e3:.1f} ms ({m_e2e / m_bare:.1f}x the bare call)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
