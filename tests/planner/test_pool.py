"""The plan's worker processes (``planner.pool``): a caller's script without a main guard runs
once, and no worker outlives the process that planned (each test runs a real script in a
child interpreter)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests import ROOT, process_alive

POOL_SCRIPT = """
import os, sys, time
sys.path.insert(0, {root!r})
from planner import pool
print("body", os.getpid(), flush=True)
p = pool.worker_pool(2)
print("workers", *sorted({{p.submit(os.getpid).result() for _ in range(6)}}), flush=True)
{tail}
"""


def _script(tmp_path: Path, tail: str) -> Path:
    path = tmp_path / "user_script.py"  # a file, as a user's script is: spawn re-imports those
    path.write_text(POOL_SCRIPT.format(root=str(ROOT), tail=tail))
    return path


def test_a_script_without_a_main_guard_runs_once(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, str(_script(tmp_path, ""))], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert [ln.split()[0] for ln in lines] == ["body", "workers"], out.stdout
    main_pid = int(lines[0].split()[1])
    workers = [int(w) for w in lines[1].split()[1:]]
    assert main_pid not in workers and len(workers) >= 1


@pytest.mark.parametrize("reaped", [True, False])
def test_workers_exit_when_the_planning_process_is_killed(tmp_path: Path, reaped: bool) -> None:
    """Killed, the planning process's workers exit, each 60 s into a task, within 10 s;
    also while its parent has not reaped it yet (a zombie): a parent that reads its stdout
    to the end (the benchmarks' children) would otherwise wait for the workers, which hold
    that stdout too, and they for the parent."""
    script = _script(tmp_path, "futs = [p.submit(time.sleep, 60) for _ in range(4)]\n"
                               "print('busy', flush=True)\ntime.sleep(120)")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        assert proc.stdout is not None
        proc.stdout.readline()
        workers = [int(w) for w in proc.stdout.readline().split()[1:]]
        assert proc.stdout.readline().strip() == "busy"
        assert workers and all(process_alive(w) for w in workers)
        os.kill(proc.pid, signal.SIGKILL)
        if reaped:
            proc.wait(10)
        deadline = time.monotonic() + 10
        while any(process_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not process_alive(proc.pid), "the planning process should be gone (or a zombie) by now"
        # each was sleeping in a 60 s task: only the watch on the parent ends it this soon
        assert not any(process_alive(w) for w in workers), "a pool worker outlived its planner"
    finally:
        proc.kill()
        proc.wait(10)


EXIT_SCRIPT = """
import sys, threading, time
sys.path.insert(0, {root!r})
from concurrent.futures import process as cf_process
from planner import pool

spawned = threading.Event()
count = [0]


def spawn(self):
    # ProcessPoolExecutor._spawn_process of CPython 3.11, with a pause between the second
    # worker's start and its entry in the pool's table of workers: the window in which an
    # exit that stops the pool counts one worker too few
    p = self._mp_context.Process(target=cf_process._process_worker, args=(
        self._call_queue, self._result_queue, self._initializer, self._initargs, self._max_tasks_per_child))
    p.start()
    count[0] += 1
    if count[0] == 2:
        spawned.set()
        time.sleep(1.0)
    self._processes[p.pid] = p


assert hasattr(cf_process.ProcessPoolExecutor, "_spawn_process")
cf_process.ProcessPoolExecutor._spawn_process = spawn
pool.start_soon(2)
assert spawned.wait(120), "the pool's second worker never started"
print("exiting", flush=True)
"""


def test_an_exit_while_the_pool_starts_does_not_hang(tmp_path: Path) -> None:
    """A script that ends while its pool is still starting (a plan over before the workers
    are up) exits: the exit waits for the start to end before the pool is stopped. Without
    that, the stop counted the workers while the second was being entered and waited for
    ever for the one it had not told to exit."""
    path = tmp_path / "exit_script.py"
    path.write_text(EXIT_SCRIPT.format(root=str(ROOT)))
    try:
        out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=60,
                             cwd=tmp_path)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError("the script did not exit within 60 s of its end") from exc
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "exiting"


SHARED_SCRIPT = """
import os, sys
sys.path.insert(0, {root!r})
from planner import pool
from tests.planner.helpers import pid_and_sum
items = list(range(300))
calls = []
out = list(pool.shared_map(pid_and_sum, items, 2, 10, 1, here=calls.append))
assert [x for chunk, _ in out for x in chunk] == items, "chunks out of order"
assert all(r[1] == sum(chunk) for chunk, r in out)
print("main", os.getpid())
print("pids", *[r[0] for _, r in out])
print("sizes", *[len(chunk) for chunk, _ in out])
print("here", len(calls), *sorted(r[0] for r in calls))
"""


def test_shared_map_makes_the_last_chunks_here_while_the_workers_start(tmp_path: Path) -> None:
    """In a process with no pool yet, ``planner.pool.shared_map`` makes chunks itself, one
    item at a time from the end, while the pool's workers start, and the workers make the
    rest: every chunk once, in order, the ones made here a tail of the items, each reported
    to ``here``. (Alone, this process would take 6 s; a pool starts in 1-2 s here.)"""
    path = tmp_path / "shared.py"
    path.write_text(SHARED_SCRIPT.format(root=str(ROOT)))
    out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = {ln.split()[0]: ln.split()[1:] for ln in out.stdout.splitlines()}
    main = lines["main"][0]
    pids = lines["pids"]
    made_here = [p == main for p in pids]
    assert any(made_here), "nothing was made while the workers started"
    assert not all(made_here), "the workers made nothing"
    first = made_here.index(True)
    assert all(made_here[first:]), f"the chunks made here are not the last ones: {made_here}"
    assert int(lines["here"][0]) == sum(made_here) and set(lines["here"][1:]) == {main}
    # the workers' chunks are of the pool's size (the last one may be shorter), the ones
    # made here of one item
    sizes = [int(n) for n in lines["sizes"]]
    assert set(sizes[:first - 1]) == {10} and 1 <= sizes[first - 1] <= 10 and set(sizes[first:]) == {1}


def test_shared_map_makes_everything_here_when_no_pool_starts(monkeypatch) -> None:
    """A pool that cannot start (here its start raises) leaves the work to this process:
    every chunk, in order, all reported to ``here``."""
    from planner import pool
    from tests.planner.helpers import pid_and_sum

    def broken(workers: int) -> None:
        raise OSError("no processes here")

    monkeypatch.setattr(pool, "worker_pool", broken)
    monkeypatch.setattr(pool, "ready", lambda workers: False)
    calls: list[tuple[int, int]] = []
    items = list(range(40))
    out = list(pool.shared_map(pid_and_sum, items, 2, 10, 1, here=calls.append))
    assert [x for chunk, _ in out for x in chunk] == items
    assert {r[0] for _, r in out} == {os.getpid()}
    assert sum(r[1] for r in calls) == sum(items) and all(r[1] == sum(c) for c, r in out)


PLAN_SCRIPT = """
import sys
sys.path.insert(0, {root!r})
import planner
from planner import region, scenes
part = planner.load_part({mesh!r})
target, ws = scenes.held_over_target(part, reach=0.3)
here = planner.plan_visibility(part, target, ws, workers=1)
region.PARALLEL_MIN_JOBS = 0
there = planner.plan_visibility(part, target, ws, workers=2)
from planner import pool
pool.worker_pool(2)  # up now (a plan this small may end before it is)
again = planner.plan_visibility(part, target, ws, workers=2)
print(here.stats["chunks_here"], there.stats["chunks_here"], again.stats["chunks_here"])
print(repr(here.visible_volume), repr(there.visible_volume), repr(again.visible_volume))
print(len(here.regions), len(there.regions), len(again.regions))
"""


def test_a_plan_makes_its_regions_here_while_its_pool_starts(tmp_path: Path) -> None:
    """The first plan on two workers in a new process (plate_holes.STL held over its target)
    makes some of its convex regions in the planning process while the pool starts
    (``stats["chunks_here"]``), one once the pool is up none; both equal the plan made on one process,
    bit for bit."""
    from tests import MESH_DIR

    path = tmp_path / "plan.py"
    path.write_text(PLAN_SCRIPT.format(root=str(ROOT), mesh=str(MESH_DIR / "plate_holes.STL")))
    out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=300,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    counts, volumes, regions = (ln.split() for ln in out.stdout.splitlines()[-3:])
    assert counts[0] == "0" and int(counts[1]) > 0 and counts[2] == "0", counts
    assert len(set(volumes)) == 1, volumes
    assert len(set(regions)) == 1, regions


HALF_SCRIPT = """
import sys, time
sys.path.insert(0, {root!r})
from planner import pool
from tests.planner.helpers import half_written, pid_after

p = pool.worker_pool(2)
[f.result() for f in [p.submit(pid_after, [0.3]) for _ in range(2)]]
start = time.monotonic()

def wait():
    if time.monotonic() - start > 1.0:
        raise TimeoutError("past the budget")

try:
    list(pool.shared_map(half_written, [30.0, 30.0], 2, 1, 1, wait=wait))
except TimeoutError:
    print("stopped", round(time.monotonic() - start, 2), flush=True)
"""


def test_a_worker_killed_while_it_sends_a_result_does_not_hold_the_exit(tmp_path: Path) -> None:
    """The budget stops a map while a worker is sending its result (the first bytes of it
    written): the worker is killed, and the interpreter still exits. Before, the pool's
    thread waited for the rest of the result for ever, and the exit waited for that thread
    (a test run whose tests had all passed never ended)."""
    path = tmp_path / "half.py"
    path.write_text(HALF_SCRIPT.format(root=str(ROOT)))
    try:
        out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=60,
                             cwd=tmp_path)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError("the script did not exit within 60 s") from exc
    assert out.returncode == 0, out.stderr[-2000:]
    assert 1.0 <= float(out.stdout.split()[1]) < 10.0, out.stdout


STOP_SCRIPT = """
import contextlib, os, sys, time
sys.path.insert(0, {root!r})
from planner import pool
from tests import process_alive as alive
from tests.planner.helpers import pid_after

def workers_now():
    p = pool.worker_pool(2)
    return sorted({{f.result() for f in [p.submit(pid_after, [0.3]) for _ in range(2)]}})

# chunks of 30 s each, over 64 KiB pickled (a dead worker's pipe then holds a writer), more
# chunks than workers
big = ([30.0] + [0.0] * 10000) * 4
workers = workers_now()
print("workers", *workers, flush=True)
start = time.monotonic()

def wait():
    if time.monotonic() - start > 1.0:
        raise TimeoutError("past the budget")

try:
    list(pool.shared_map(pid_after, big, 2, 10001, 1, wait=wait))
except TimeoutError:
    print("stopped", round(time.monotonic() - start, 2), flush=True)
time.sleep(0.5)
print("dead", *[w for w in workers if not alive(w)], flush=True)
# the caller stops reading after the first chunk (its own check raised): the rest stop too
second = workers_now()
print("second", *second, flush=True)
start = time.monotonic()
try:
    with contextlib.closing(pool.shared_map(pid_after, [0.1] + [0.0] * 10000 + big, 2, 10001, 1)) as made:
        for chunk, pid in made:
            raise TimeoutError("past the region limit")
except TimeoutError:
    print("closed", round(time.monotonic() - start, 2), flush=True)
time.sleep(0.5)
print("dead2", *[w for w in second if not alive(w)], flush=True)
print("third", *workers_now(), flush=True)
"""


def test_shared_map_stops_its_busy_workers_when_its_caller_stops(tmp_path: Path) -> None:
    """A chunk on the pool that runs past the caller's budget does not hold it: the ``wait``
    check, called while the chunk is awaited, raises within a poll of the budget, the map
    passes it on, and the pool's workers, each 30 s into a chunk of over 64 KiB, are killed
    (they would take the cores from what runs next); so are they when the caller stops
    reading after a chunk; each time the next map starts a new pool, and the interpreter
    exits (on 3.10 a dead worker's pipe could hold it)."""
    path = tmp_path / "stop.py"
    path.write_text(STOP_SCRIPT.format(root=str(ROOT)))
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = {ln.split()[0]: ln.split()[1:] for ln in out.stdout.splitlines()}
    first, second, third = ([int(w) for w in lines[k]] for k in ("workers", "second", "third"))
    assert len(first) == len(second) == len(third) == 2, out.stdout
    assert 1.0 <= float(lines["stopped"][0]) < 3.0, out.stdout
    assert [int(w) for w in lines["dead"]] == first, out.stdout
    assert float(lines["closed"][0]) < 3.0, out.stdout
    assert [int(w) for w in lines["dead2"]] == second, out.stdout
    assert not set(second) & set(first) and not set(third) & set(second), out.stdout  # new pools
    assert time.monotonic() - t0 < 30.0  # nobody waited for the 30 s chunks
