"""Run a real ``visplan serve`` in a subprocess on a free loopback port (tests, benchmarks)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Any, Mapping

import httpx


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _VisplanProcess:
    """What :class:`ServerProcess` and :class:`WorkerProcess` share: a ``python -m service.cli``
    child with this checkout on its path, its output in ``log_path``, and a SIGTERM stop."""

    log_path: Path
    proc: subprocess.Popen[bytes] | None
    env: dict[str, str]

    def _popen(self, args: list[str], **popen: Any) -> subprocess.Popen[bytes]:
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parent.parent)
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env.update(self.env)
        with open(self.log_path, "ab") as log:
            return subprocess.Popen([sys.executable, "-m", "service.cli", *args], env=env,
                                    stdout=log, stderr=subprocess.STDOUT, cwd=root, **popen)

    def log(self) -> str:
        """The process's output so far (its last 20,000 characters)."""
        try:
            return self.log_path.read_text(errors="replace")[-20000:]
        except FileNotFoundError:
            return ""

    def kill(self) -> int | None:  # pragma: no cover - each kind says how it is killed
        raise NotImplementedError

    def stop(self, timeout: float = 30.0) -> int | None:
        """SIGTERM and wait (the clean shutdown); killed if it does not end in ``timeout``."""
        if self.proc is None or self.proc.poll() is not None:
            return None if self.proc is None else self.proc.returncode
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return self.kill()


class ServerProcess(_VisplanProcess):
    """``python -m service.cli serve`` on 127.0.0.1:<free port> with a data folder.

    Use as a context manager, or call :meth:`start` / :meth:`stop` (SIGTERM, clean) /
    :meth:`kill` (SIGKILL, a crash). ``env`` adds environment variables (VISPLAN_*).
    """

    def __init__(self, data_dir: str | os.PathLike[str], *, workers: int = 1,
                 env: Mapping[str, str] | None = None, port: int | None = None,
                 log_path: str | os.PathLike[str] | None = None) -> None:
        self.data_dir = Path(data_dir)
        self.workers = workers
        self.env = dict(env or {})
        self._fixed_port = port is not None
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log_path = Path(log_path) if log_path else self.data_dir.parent / (
            self.data_dir.name + f"-server-{self.port}.log")
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 60.0) -> "ServerProcess":
        """Start the server and wait until /readyz answers 200. If another process took the
        free port in the meantime, try again on a new one."""
        for attempt in range(3):
            try:
                return self._start(timeout)
            except RuntimeError as e:
                if self._fixed_port or "address already in use" not in str(e).lower() \
                        or attempt == 2:
                    raise
                self.port = free_port()
                self.url = f"http://127.0.0.1:{self.port}"
        raise AssertionError("unreachable")  # pragma: no cover

    def _start(self, timeout: float) -> "ServerProcess":
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.proc = self._popen(["serve", "--host", "127.0.0.1", "--port", str(self.port),
                                 "--data-dir", str(self.data_dir), "--workers", str(self.workers)])
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}:\n{self.log()}")
            try:
                if httpx.get(self.url + "/readyz", timeout=2.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.kill()
        raise RuntimeError(f"server not ready after {timeout} s:\n{self.log()}")

    def kill(self) -> int | None:
        """SIGKILL and wait: a crash (its workers die with it)."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.kill()
        return self.proc.wait(30)

    def __enter__(self) -> "ServerProcess":
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


class RedisServer:
    """A ``redis-server`` of its own on a free loopback port, without persistence (a restart
    loses every message, as the machine's Redis does): a broker that tests and benchmarks can
    stop and restart without disturbing anything else."""

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.port = free_port()
        self.folder = Path(folder)
        self.proc: subprocess.Popen[bytes] | None = None
        self.url = f"redis://127.0.0.1:{self.port}/0"

    def start(self, timeout: float = 20.0) -> "RedisServer":
        """Start it and wait until it answers PING."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(
            ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
             "--appendonly", "no", "--dir", str(self.folder)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.5) as s:
                    s.sendall(b"PING\r\n")
                    if s.recv(16).startswith(b"+PONG"):
                        return self
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"redis-server did not answer on port {self.port}")

    def stop(self) -> None:
        """Kill it (what it held is gone)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def restart(self) -> None:
        """Kill it and start it again on the same port, empty."""
        self.stop()
        self.start()

    def close(self) -> None:
        """Stop it for good."""
        self.stop()


class WorkerProcess(_VisplanProcess):
    """``python -m service.cli worker`` (a Celery worker of visplan jobs) with its own data
    folder; the broker and store come from ``env`` (VISPLAN_BROKER_URL, VISPLAN_DATABASE_URL).

    :meth:`start` waits until the worker is connected and consuming ("ready" in its log);
    :meth:`stop` is a warm shutdown (SIGTERM), :meth:`kill` a crash of the whole worker (its
    process group: the Celery parent and its pool processes).
    """

    def __init__(self, data_dir: str | os.PathLike[str], *, concurrency: int = 1,
                 env: Mapping[str, str] | None = None, name: str = "w",
                 log_path: str | os.PathLike[str] | None = None) -> None:
        self.data_dir = Path(data_dir)
        self.concurrency = concurrency
        self.env = dict(env or {})
        self.name = name
        self.log_path = Path(log_path) if log_path else self.data_dir.parent / (
            self.data_dir.name + f"-worker-{name}.log")
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 60.0) -> "WorkerProcess":
        """Start the worker and wait until it consumes from the broker."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.log_path.write_bytes(b"")  # the readiness line is looked for in this start's log
        self.proc = self._popen(["worker", "--data-dir", str(self.data_dir),
                                 "--concurrency", str(self.concurrency),
                                 "--hostname", f"visplan-{self.name}@{socket.gethostname()}"],
                                start_new_session=True)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"worker exited with {self.proc.returncode}:\n{self.log()}")
            if ": ready, taking " in self.log():
                return self
            time.sleep(0.1)
        self.kill()
        raise RuntimeError(f"worker not ready after {timeout} s:\n{self.log()}")

    def pool_pids(self) -> list[int]:
        """The pids of the worker's pool processes (its children)."""
        if self.proc is None:
            return []
        try:
            kids = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text()
        except OSError:
            return []
        return [int(p) for p in kids.split()]

    def kill(self) -> int | None:
        """SIGKILL of the worker's whole process group (a crash of its host) and wait."""
        if self.proc is None:
            return None
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return self.proc.wait(30)

    def __enter__(self) -> "WorkerProcess":
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.stop() is None and self.proc is not None:
            self.kill()


_VALIDATE_JS = r"""
const fs = require('fs');
const validator = require(process.argv[1]);
const data = fs.readFileSync(0);
validator.validateBytes(new Uint8Array(data), {maxIssues: 200})
  .then((report) => { process.stdout.write(JSON.stringify(report)); })
  .catch((err) => { process.stderr.write(String(err)); process.exit(2); });
"""


def gltf_validator_report(glb: bytes, root: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Validate ``glb`` with the Khronos glTF validator (npm ``gltf-validator``, installed in
    ``<root>/node_modules`` by ``npm install --no-save gltf-validator@2.0.0-dev.3.10``) and
    return its report (``report["issues"]["numErrors"]`` etc.).

    Raises RuntimeError when node or the validator is missing, so a test using it fails
    rather than skips.
    """
    import json
    import shutil

    root = Path(root) if root else Path(__file__).resolve().parent.parent
    module = root / "node_modules" / "gltf-validator"
    node = shutil.which("node")
    if node is None or not (module / "package.json").is_file():
        raise RuntimeError(
            f"the Khronos glTF validator is missing ({'node' if node is None else module}); "
            f"install it with: npm install --no-save gltf-validator@2.0.0-dev.3.10")
    p = subprocess.run([node, "-e", _VALIDATE_JS, str(module)], input=glb,
                       capture_output=True, timeout=120)
    if p.returncode != 0:
        raise RuntimeError(f"gltf-validator failed: {p.stderr.decode(errors='replace')}")
    return json.loads(p.stdout)
