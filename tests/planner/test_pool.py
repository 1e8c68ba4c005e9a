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

from tests import ROOT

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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is gone for our purpose (its parent, the forkserver, has not reaped it yet)
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_script_without_a_main_guard_runs_once(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, str(_script(tmp_path, ""))], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.splitlines()
    assert [ln.split()[0] for ln in lines] == ["body", "workers"], out.stdout
    main_pid = int(lines[0].split()[1])
    workers = [int(w) for w in lines[1].split()[1:]]
    assert main_pid not in workers and len(workers) >= 1


def test_workers_exit_when_the_planning_process_is_killed(tmp_path: Path) -> None:
    script = _script(tmp_path, "futs = [p.submit(time.sleep, 60) for _ in range(4)]\n"
                               "print('busy', flush=True)\ntime.sleep(120)")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        assert proc.stdout is not None
        proc.stdout.readline()
        workers = [int(w) for w in proc.stdout.readline().split()[1:]]
        assert proc.stdout.readline().strip() == "busy"
        assert workers and all(_alive(w) for w in workers)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        # each was sleeping in a 60 s task: only the watch on the parent ends it this soon
        assert not any(_alive(w) for w in workers), "a pool worker outlived its planner"
    finally:
        if proc.poll() is None:
            proc.kill()
