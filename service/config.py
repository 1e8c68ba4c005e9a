"""Settings of the visplan service, read from the environment.

Every setting has an environment variable (listed on :class:`Settings`); ``visplan serve``
overrides the data folder and the worker count from its command line.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

#: Default upload limit: 64 MiB.
DEFAULT_MAX_UPLOAD_BYTES = 64 * 1024 * 1024


def _int(env: Mapping[str, str], name: str, default: int) -> int:
    raw = env.get(name, "").strip()
    if not raw:
        return default
    try:
        return int(raw)
    except ValueError:
        raise ValueError(f"{name}={raw!r} is not an integer") from None


def _float(env: Mapping[str, str], name: str, default: float) -> float:
    raw = env.get(name, "").strip()
    if not raw:
        return default
    try:
        return float(raw)
    except ValueError:
        raise ValueError(f"{name}={raw!r} is not a number") from None


def key_owner(api_key: str) -> str:
    """The owner id of an API key: a short digest, so that raw keys are never stored."""
    return "key_" + hashlib.sha256(api_key.encode("utf-8")).hexdigest()[:16]


@dataclass(frozen=True)
class Settings:
    """Configuration of one service instance.

    Attributes (environment variable in brackets):

    - ``data_dir`` [VISPLAN_DATA_DIR]: folder of the SQLite database and all artifacts.
    - ``database_url`` [VISPLAN_DATABASE_URL]: SQLAlchemy URL of the job store; default
      ``sqlite:///<data_dir>/visplan.db``; ``postgresql+psycopg://...`` works as well.
    - ``database_schema`` [VISPLAN_DATABASE_SCHEMA]: PostgreSQL schema of the tables (optional).
    - ``workers`` [VISPLAN_WORKERS]: number of planning worker processes.
    - ``job_timeout`` [VISPLAN_JOB_TIMEOUT]: per-job time limit in seconds.
    - ``max_attempts`` [VISPLAN_MAX_ATTEMPTS]: how many times a job may lose its worker
      (killed, out of memory, server crash) before it is failed.
    - ``max_upload_bytes`` [VISPLAN_MAX_UPLOAD_BYTES]: largest accepted part file.
    - ``max_triangles`` [VISPLAN_MAX_TRIANGLES]: largest accepted triangle count.
    - ``api_keys`` [VISPLAN_API_KEYS]: comma-separated keys; empty means no authentication.
    - ``debug_job_delay`` [VISPLAN_DEBUG_JOB_DELAY]: seconds every job waits before
      planning (fault-injection for tests and demos; 0 in production).
    - ``parse_memory_mb`` [VISPLAN_PARSE_MEMORY_MB]: address space (MiB) a parsing child
      process may add to its start-up size (uploads, submit validation, mesh export).
    - ``parse_timeout`` [VISPLAN_PARSE_TIMEOUT]: seconds a parsing child process may take.
    - ``parse_concurrency`` [VISPLAN_PARSE_CONCURRENCY]: parsing child processes at a time.
    - ``max_expanded_bytes`` [VISPLAN_MAX_EXPANDED_BYTES]: largest uncompressed size of an
      archive upload (3MF), all members together and each member.
    - ``max_compression_ratio`` [VISPLAN_MAX_COMPRESSION_RATIO]: largest uncompressed /
      compressed ratio of an archive upload.
    - ``retention_days`` [VISPLAN_RETENTION_DAYS]: plans and parts older than this are
      deleted by the server (0: kept forever).
    - ``retention_sweep_seconds`` [VISPLAN_RETENTION_SWEEP_SECONDS]: seconds between sweeps.
    - ``quota_parts``, ``quota_bytes``, ``quota_live_jobs`` [VISPLAN_QUOTA_PARTS,
      VISPLAN_QUOTA_BYTES, VISPLAN_QUOTA_LIVE_JOBS]: per API key, most parts, bytes of part
      files, and queued or running plans (0: no limit); past one the request gets 429.
    - ``metrics_key`` [VISPLAN_METRICS_KEY]: when set, ``/metrics`` needs
      ``Authorization: Bearer <metrics_key>`` (it shows queue depth across API keys).
    """

    data_dir: Path = Path("./data")
    database_url: str = ""
    database_schema: str | None = None
    workers: int = 2
    job_timeout: float = 900.0
    max_attempts: int = 3
    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES
    max_triangles: int | None = None
    api_keys: tuple[str, ...] = field(default=(), repr=False)
    debug_job_delay: float = 0.0
    parse_memory_mb: int = 2048
    parse_timeout: float = 300.0
    parse_concurrency: int = 2
    max_expanded_bytes: int = 512 * 1024 * 1024
    max_compression_ratio: float = 100.0
    retention_days: float = 0.0
    retention_sweep_seconds: float = 3600.0
    quota_parts: int = 0
    quota_bytes: int = 0
    quota_live_jobs: int = 0
    metrics_key: str = field(default="", repr=False)

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: object) -> "Settings":
        """Settings from environment variables (``os.environ`` by default), then ``overrides``."""
        env = os.environ if env is None else env
        keys = tuple(k.strip() for k in env.get("VISPLAN_API_KEYS", "").split(",") if k.strip())
        max_tri = _int(env, "VISPLAN_MAX_TRIANGLES", 0)
        s = cls(
            data_dir=Path(env.get("VISPLAN_DATA_DIR", "./data")),
            database_url=env.get("VISPLAN_DATABASE_URL", "").strip(),
            database_schema=env.get("VISPLAN_DATABASE_SCHEMA", "").strip() or None,
            workers=_int(env, "VISPLAN_WORKERS", 2),
            job_timeout=_float(env, "VISPLAN_JOB_TIMEOUT", 900.0),
            max_attempts=_int(env, "VISPLAN_MAX_ATTEMPTS", 3),
            max_upload_bytes=_int(env, "VISPLAN_MAX_UPLOAD_BYTES", DEFAULT_MAX_UPLOAD_BYTES),
            max_triangles=max_tri or None,
            api_keys=keys,
            debug_job_delay=_float(env, "VISPLAN_DEBUG_JOB_DELAY", 0.0),
            parse_memory_mb=_int(env, "VISPLAN_PARSE_MEMORY_MB", 2048),
            parse_timeout=_float(env, "VISPLAN_PARSE_TIMEOUT", 300.0),
            parse_concurrency=_int(env, "VISPLAN_PARSE_CONCURRENCY", 2),
            max_expanded_bytes=_int(env, "VISPLAN_MAX_EXPANDED_BYTES", 512 * 1024 * 1024),
            max_compression_ratio=_float(env, "VISPLAN_MAX_COMPRESSION_RATIO", 100.0),
            retention_days=_float(env, "VISPLAN_RETENTION_DAYS", 0.0),
            retention_sweep_seconds=_float(env, "VISPLAN_RETENTION_SWEEP_SECONDS", 3600.0),
            quota_parts=_int(env, "VISPLAN_QUOTA_PARTS", 0),
            quota_bytes=_int(env, "VISPLAN_QUOTA_BYTES", 0),
            quota_live_jobs=_int(env, "VISPLAN_QUOTA_LIVE_JOBS", 0),
            metrics_key=env.get("VISPLAN_METRICS_KEY", "").strip(),
        )
        if overrides:
            s = replace(s, **overrides)  # type: ignore[arg-type]
        return s.resolved()

    def resolved(self) -> "Settings":
        """A copy with an absolute data folder and a concrete database URL, checked."""
        data_dir = Path(self.data_dir).expanduser().resolve()
        url = self.database_url or f"sqlite:///{data_dir / 'visplan.db'}"
        if url.startswith("postgresql://"):
            url = "postgresql+psycopg://" + url[len("postgresql://"):]
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be at least 1, got {self.max_attempts}")
        if self.job_timeout <= 0:
            raise ValueError(f"job_timeout must be positive, got {self.job_timeout}")
        if self.parse_memory_mb < 64:
            raise ValueError(f"parse_memory_mb must be at least 64, got {self.parse_memory_mb}")
        if self.parse_timeout <= 0 or self.parse_concurrency < 1:
            raise ValueError("parse_timeout must be positive and parse_concurrency at least 1")
        if self.max_expanded_bytes < 1 or self.max_compression_ratio < 1:
            raise ValueError("max_expanded_bytes and max_compression_ratio must be at least 1")
        if self.retention_days < 0 or self.retention_sweep_seconds <= 0:
            raise ValueError("retention_days must be >= 0 and retention_sweep_seconds > 0")
        if min(self.quota_parts, self.quota_bytes, self.quota_live_jobs) < 0:
            raise ValueError("quotas must be >= 0 (0: no limit)")
        return replace(self, data_dir=data_dir, database_url=url)

    @property
    def owners(self) -> dict[str, str]:
        """Map of API key to owner id (empty when authentication is off)."""
        return {k: key_owner(k) for k in self.api_keys}
