"""Settings of the visplan service, read from the environment.

:class:`Settings` is a :class:`pydantic_settings.BaseSettings`: every field is read from the
environment variable ``VISPLAN_<FIELD>`` (``VISPLAN_WORKERS`` for ``workers``), the one
source of every ``VISPLAN_*`` setting of the server, ``visplan serve``'s host, port and log
level included. ``visplan serve`` overrides the host, port, data folder and worker count from
its command line. An invalid value is one line naming the variable (:meth:`Settings.from_env`).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path
from typing import Annotated, Any, Mapping

from pydantic import Field, ValidationError, field_validator
from pydantic_settings import BaseSettings, EnvSettingsSource, NoDecode, SettingsConfigDict

#: Default upload limit: 64 MiB.
DEFAULT_MAX_UPLOAD_BYTES = 64 * 1024 * 1024
ENV_PREFIX = "VISPLAN_"
LOG_LEVELS = ("CRITICAL", "ERROR", "WARNING", "INFO", "DEBUG")


def key_owner(api_key: str) -> str:
    """The owner id of an API key: a short digest, so that raw keys are never stored."""
    return "key_" + hashlib.sha256(api_key.encode("utf-8")).hexdigest()[:16]


def env_name(field: str) -> str:
    """The environment variable of a setting (``workers`` -> ``VISPLAN_WORKERS``)."""
    return ENV_PREFIX + field.upper()


class Settings(BaseSettings):
    """Configuration of one service instance.

    Attributes (environment variable in brackets):

    - ``data_dir`` [VISPLAN_DATA_DIR]: folder of the SQLite database and all artifacts.
    - ``database_url`` [VISPLAN_DATABASE_URL]: SQLAlchemy URL of the job store; default
      ``sqlite:///<data_dir>/visplan.db``; ``postgresql+psycopg://...`` works as well.
    - ``database_schema`` [VISPLAN_DATABASE_SCHEMA]: PostgreSQL schema of the tables (optional).
    - ``host``, ``port`` [VISPLAN_HOST, VISPLAN_PORT]: where ``visplan serve`` listens (port 0:
      any free port).
    - ``log_level`` [VISPLAN_LOG_LEVEL]: server log level (stderr).
    - ``workers`` [VISPLAN_WORKERS]: number of planning worker processes.
    - ``job_timeout`` [VISPLAN_JOB_TIMEOUT]: per-job time limit in seconds. The planner gets
      95 % of it as its budget and stops itself with a ``too_complex`` error naming the
      stage; a job still running :attr:`kill_after` seconds after its start is killed.
    - ``max_attempts`` [VISPLAN_MAX_ATTEMPTS]: how many times a job may lose its worker
      (killed, out of memory, server crash) before it is failed.
    - ``max_upload_bytes`` [VISPLAN_MAX_UPLOAD_BYTES]: largest accepted part file.
    - ``max_triangles`` [VISPLAN_MAX_TRIANGLES]: largest accepted triangle count (0: none).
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
    - ``executor`` [VISPLAN_EXECUTOR]: ``local`` (worker processes of this server, the
      embedded default) or ``celery`` (jobs go to a Celery broker; ``visplan worker``
      processes on any host run them: :mod:`service.distributed`).
    - ``broker_url`` [VISPLAN_BROKER_URL]: the Celery broker (``redis://...`` or
      ``amqp://...``); needed with ``executor=celery``.
    - ``result_backend`` [VISPLAN_RESULT_BACKEND]: Celery's result backend, which only the
      fanned-out plans' pieces use; default the broker when it is Redis, else the job store's
      PostgreSQL database (``db+postgresql+psycopg://...``).
    - ``artifact_store`` [VISPLAN_ARTIFACT_STORE]: ``files`` (the data folder holds every
      artifact) or ``database`` (the bytes live in the job store's database as well and the
      folder is a cache: no shared disk needed); default ``database`` with
      ``executor=celery``, else ``files``.
    - ``heartbeat_seconds`` [VISPLAN_HEARTBEAT_SECONDS]: how often a Celery worker records
      that its job is alive; a running job silent for ``lease_heartbeats`` of these
      [VISPLAN_LEASE_HEARTBEATS] lost its worker and is re-queued (or failed).
    - ``fan_out_regions`` [VISPLAN_FAN_OUT_REGIONS]: a Celery plan with at least this many
      convex regions (after those inside others are dropped) is unioned as a group of
      pieces spread over the workers (0: never).
    """

    # an empty variable means the default, as it always has; the bounds below are the ones
    # the settings were always checked against (port: what a TCP port can be)
    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, env_ignore_empty=True,
                                      frozen=True, extra="forbid")

    data_dir: Path = Path("./data")
    database_url: str = ""
    database_schema: str | None = None
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)  # 0: any free port
    log_level: str = "INFO"
    workers: int = Field(2, ge=1)
    job_timeout: float = Field(900.0, gt=0)
    max_attempts: int = Field(3, ge=1)
    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES
    max_triangles: int | None = None
    api_keys: Annotated[tuple[str, ...], NoDecode] = Field((), repr=False)
    debug_job_delay: float = 0.0
    parse_memory_mb: int = Field(2048, ge=64)
    parse_timeout: float = Field(300.0, gt=0)
    parse_concurrency: int = Field(2, ge=1)
    max_expanded_bytes: int = Field(512 * 1024 * 1024, ge=1)
    max_compression_ratio: float = Field(100.0, ge=1)
    retention_days: float = Field(0.0, ge=0)
    retention_sweep_seconds: float = Field(3600.0, gt=0)
    quota_parts: int = Field(0, ge=0)
    quota_bytes: int = Field(0, ge=0)
    quota_live_jobs: int = Field(0, ge=0)
    metrics_key: str = Field("", repr=False)
    executor: str = "local"
    broker_url: str = Field("", repr=False)
    result_backend: str = Field("", repr=False)
    artifact_store: str = ""
    heartbeat_seconds: float = Field(2.0, gt=0)
    lease_heartbeats: int = Field(10, ge=2)
    fan_out_regions: int = Field(600, ge=0)

    @field_validator("api_keys", mode="before")
    @classmethod
    def _split_keys(cls, value: Any) -> Any:
        if isinstance(value, str):
            return tuple(k.strip() for k in value.split(",") if k.strip())
        return value

    @field_validator("database_url", "metrics_key", "host", mode="before")
    @classmethod
    def _strip(cls, value: Any) -> Any:
        return value.strip() if isinstance(value, str) else value

    @field_validator("database_schema", mode="before")
    @classmethod
    def _schema(cls, value: Any) -> Any:
        if isinstance(value, str):
            return value.strip() or None
        return value

    @field_validator("executor", "artifact_store", mode="before")
    @classmethod
    def _choice(cls, value: Any, info: Any) -> Any:
        if isinstance(value, str):
            value = value.strip().lower()
            allowed = {"executor": ("local", "celery"),
                       "artifact_store": ("", "files", "database")}[info.field_name]
            if value not in allowed:
                raise ValueError(f"use one of {', '.join(a for a in allowed if a)}")
        return value

    @field_validator("max_triangles", mode="after")
    @classmethod
    def _no_limit(cls, value: int | None) -> int | None:
        return value or None  # 0: no limit

    @field_validator("log_level", mode="before")
    @classmethod
    def _level(cls, value: Any) -> Any:
        if isinstance(value, str):
            value = value.strip().upper()
            if value not in LOG_LEVELS:
                raise ValueError(f"use one of {', '.join(LOG_LEVELS)}")
        return value

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: object) -> Settings:
        """Settings from environment variables (``os.environ`` by default), then ``overrides``,
        resolved. Raises ValueError with one line naming each bad variable."""
        source = _MappingEnvSource(cls, os.environ if env is None else env)
        try:
            # model_validate, not cls(...): only the given mapping is read, not os.environ
            s = cls.model_validate({**source(), **overrides})
        except ValidationError as e:
            raise ValueError(describe(e)) from None
        return s.resolved()

    def resolved(self) -> Settings:
        """A copy with an absolute data folder and a concrete database URL."""
        data_dir = Path(self.data_dir).expanduser().resolve()
        url = self.database_url or f"sqlite:///{data_dir / 'visplan.db'}"
        if url.startswith("postgresql://"):
            url = "postgresql+psycopg://" + url[len("postgresql://"):]
        store = self.artifact_store or ("database" if self.executor == "celery" else "files")
        backend = self.result_backend
        if not backend and self.executor == "celery":
            if self.broker_url.startswith(("redis://", "rediss://")):
                backend = self.broker_url
            elif url.startswith("postgresql"):
                backend = "db+" + url
        return self.model_copy(update={"data_dir": data_dir, "database_url": url,
                                       "artifact_store": store, "result_backend": backend})

    def check_distributed(self) -> None:
        """Raise ValueError (one line naming the variables) if ``executor=celery`` lacks what
        it needs: a broker, and a job store every host reaches (not SQLite)."""
        if self.executor != "celery":
            return
        if not self.broker_url:
            raise ValueError(f"{env_name('executor')}=celery needs {env_name('broker_url')} "
                             f"(redis://host:6379/0 or amqp://user:password@host:5672//)")
        if self.database_url.startswith("sqlite"):
            raise ValueError(f"{env_name('executor')}=celery needs a job store every host "
                             f"reaches: set {env_name('database_url')}=postgresql://...")
        if not self.result_backend:
            raise ValueError(f"{env_name('executor')}=celery with this broker needs "
                             f"{env_name('result_backend')} (or a PostgreSQL job store)")

    @property
    def kill_after(self) -> float:
        """Seconds after which a running job is killed (failed ``timeout``): the time limit
        and a grace of 5 % of it, at least 2 s. The planner stops itself at 95 % of the limit,
        but only between the pieces of a stage; the grace lets a stage in progress reach
        that check, so the killing is the backstop and the user gets the planner's reason."""
        return self.job_timeout + max(2.0, 0.05 * self.job_timeout)

    @property
    def owners(self) -> dict[str, str]:
        """Map of API key to owner id (empty when authentication is off)."""
        return {k: key_owner(k) for k in self.api_keys}

    def configure_logging(self) -> None:
        """The server's log format on stderr, at :attr:`log_level`."""
        import sys

        logging.basicConfig(level=self.log_level,
                            format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                            stream=sys.stderr)


class _MappingEnvSource(EnvSettingsSource):
    """The environment source over a given mapping instead of ``os.environ``."""

    def __init__(self, settings_cls: type[BaseSettings], env: Mapping[str, str]) -> None:
        self._env = env
        super().__init__(settings_cls)

    def _load_env_vars(self) -> Mapping[str, str | None]:
        # names matched case-insensitively, as on os.environ; blank values mean unset
        return {(k if self.case_sensitive else k.lower()): v for k, v in self._env.items()
                if v.strip()}


def describe(error: ValidationError) -> str:
    """One line for a settings validation error: each bad variable, its value and why."""
    parts = []
    for err in error.errors():
        field = str(err["loc"][0]) if err["loc"] else "settings"
        value = err.get("input")
        shown = "" if isinstance(value, dict) else f"={value!r}"
        if field in Settings.model_fields and Settings.model_fields[field].repr is False:
            shown = ""  # keys are not printed
        parts.append(f"{env_name(field)}{shown}: {err['msg']}")
    return "invalid settings: " + "; ".join(parts)
