"""Benchmark: the API stays responsive and small while a large part is parsed (not a test;
prints its figures).

Against a real ``visplan serve`` subprocess, uploads a 327,680-triangle STL (an icosphere,
subdivision 7) while a client polls ``/healthz`` every 20 ms and the API process's RSS is
sampled. Baselines from the same run: ``/healthz`` latency and RSS on the idle server, and the
time of the bare in-process parse (``planner.load_part`` + the face list) of the same bytes.
Targets (issue 13): API RSS under 300 MB and ``/healthz`` p99 under 50 ms during the upload.

    python benchmarks/bench_upload.py [--subdivisions 7] [--workers 1]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from service import planning  # noqa: E402
from service.testing import ServerProcess  # noqa: E402


def pct(values: list[float], q: float) -> float:
    """The q-th percentile (0..100) of ``values``, nearest rank."""
    s = sorted(values)
    k = max(0, min(len(s) - 1, int(round(q / 100 * len(s) + 0.5)) - 1))
    return s[k]


def rss_mb(pid: int) -> float:
    """Resident set size of ``pid`` in MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def poll_healthz(url: str, pid: int, stop: threading.Event, lat: list[float],
                 rss: list[float]) -> None:
    """Poll /healthz every 20 ms and sample the RSS of ``pid`` until ``stop``."""
    with httpx.Client(base_url=url, timeout=30) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            c.get("/healthz").raise_for_status()
            lat.append(time.perf_counter() - t0)
            rss.append(rss_mb(pid))
            time.sleep(0.02)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subdivisions", type=int, default=7)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--idle-seconds", type=float, default=3.0)
    args = ap.parse_args(argv)

    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=args.subdivisions, radius=50.0)
    stl = bytes(mesh.export(file_type="stl"))
    print(f"part: icosphere({args.subdivisions}), {len(mesh.faces)} triangles, "
          f"{len(stl) / 1e6:.1f} MB binary STL")

    t0 = time.perf_counter()
    part = planning.load_part(stl, "stl", "mm", None, name="bench")
    planning.face_list(part)
    bare = time.perf_counter() - t0
    del part

    with tempfile.TemporaryDirectory() as tmp, \
            ServerProcess(Path(tmp) / "data", workers=args.workers) as srv:
        assert srv.proc is not None
        pid = srv.proc.pid
        idle_lat: list[float] = []
        idle_rss: list[float] = []
        stop = threading.Event()
        t = threading.Thread(target=poll_healthz, args=(srv.url, pid, stop, idle_lat, idle_rss))
        t.start()
        time.sleep(args.idle_seconds)
        stop.set()
        t.join()

        up_lat: list[float] = []
        up_rss: list[float] = []
        stop = threading.Event()
        t = threading.Thread(target=poll_healthz, args=(srv.url, pid, stop, up_lat, up_rss))
        t.start()
        t0 = time.perf_counter()
        r = httpx.post(srv.url + "/v1/parts", params={"filename": "ico.stl", "units": "mm"},
                       content=stl, timeout=600)
        upload = time.perf_counter() - t0
        stop.set()
        t.join()
        after = rss_mb(pid)
        if r.status_code != 201:
            print(f"upload failed: {r.status_code} {r.text[:500]}")
            return 1

    print(f"\nbare in-process parse + faces (this process): {bare:7.2f} s")
    print(f"upload through the API (parse in a child):     {upload:7.2f} s  "
          f"({r.json()['face_count']} faces)")
    print(f"\n/healthz, every 20 ms      n    p50 ms   p99 ms   max ms")
    for name, lat in (("idle", idle_lat), ("during upload", up_lat)):
        print(f"  {name:<16} {len(lat):6d} {pct(lat, 50) * 1e3:8.2f} {pct(lat, 99) * 1e3:8.2f} "
              f"{max(lat) * 1e3:8.2f}")
    print(f"\nAPI process RSS: idle {max(idle_rss):.0f} MB, peak during upload "
          f"{max(up_rss):.0f} MB, after {after:.0f} MB (target < 300 MB)")
    print(f"/healthz p99 during upload: {pct(up_lat, 99) * 1e3:.1f} ms (target < 50 ms; idle "
          f"{pct(idle_lat, 99) * 1e3:.1f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
