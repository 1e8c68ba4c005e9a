"""The job store: the single source of truth for parts, plan jobs and their artifacts.

:class:`JobStore` is the interface the API and the executors use; :class:`SqlJobStore` is its
SQLAlchemy Core implementation (SQLite in WAL mode by default, PostgreSQL via a URL).

Every state change is one conditional ``UPDATE`` (compare-and-set on the job's status and
attempt number), so a worker that lost its job — canceled, timed out, or re-queued after a
crash — can never overwrite the job's newer state.
"""

from __future__ import annotations

import abc
import contextlib
import itertools
import json
import secrets
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence, TypeVar

import sqlalchemy as sa
from sqlalchemy.engine import Engine
from sqlalchemy.exc import IntegrityError

#: Job states. ``queued`` and ``running`` are live; the other three are final.
QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELED = "queued", "running", "succeeded", "failed", "canceled"
STATUSES: tuple[str, ...] = (QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELED)
FINAL_STATUSES: frozenset[str] = frozenset({SUCCEEDED, FAILED, CANCELED})

#: Job kinds: a plan (one target's viewing region) or a coverage (issue 17: the fewest views
#: of a set of targets). The stored request says which (``request["kind"]``, absent for a
#: plan), which is what the workers dispatch on; the id starts with the kind's prefix, so
#: that listings filter by kind in SQL.
PLAN, COVERAGE = "plan", "coverage"
JOB_ID_PREFIXES: dict[str, str] = {PLAN: "pln_", COVERAGE: "cov_"}


def job_kind(request: dict[str, Any]) -> str:
    """The kind of a stored job request (:data:`PLAN` when it names none)."""
    return str(request.get("kind") or PLAN)


def new_job_id(kind: str = PLAN) -> str:
    """A fresh job id of ``kind`` (its prefix and 20 random hex digits)."""
    return JOB_ID_PREFIXES[kind] + secrets.token_hex(10)


class IdempotencyConflict(Exception):
    """An ``Idempotency-Key`` that was already used by the same owner with another body."""

    def __init__(self, job_id: str) -> None:
        super().__init__(job_id)
        self.job_id = job_id


@dataclass(frozen=True)
class PartRecord:
    """Metadata of an uploaded part (its files are artifacts)."""

    id: str
    owner: str
    sha256: str
    filename: str | None
    format: str
    units: str | None
    size_bytes: int
    triangle_count: int
    vertex_count: int
    face_count: int
    bounds: list[list[float]]
    watertight: bool
    created_at: float


@dataclass(frozen=True)
class JobRecord:
    """One plan job as the store holds it."""

    seq: int
    id: str
    owner: str
    part_id: str
    request: dict[str, Any]
    request_hash: str
    idempotency_key: str | None
    status: str
    stage: str
    fraction: float
    attempts: int
    lost_attempts: int
    worker: str | None
    worker_pid: int | None
    error_kind: str | None
    error: str | None
    notes: list[str]
    stats: dict[str, Any]
    created_at: float
    started_at: float | None
    finished_at: float | None
    updated_at: float
    #: last sign of life of the attempt's worker (claim, progress, heartbeat), epoch seconds
    heartbeat_at: float | None = None
    #: when a queued job was last handed to a distributed queue (None: not yet)
    dispatched_at: float | None = None

    @property
    def final(self) -> bool:
        """Whether the job reached a final state (succeeded, failed or canceled)."""
        return self.status in FINAL_STATUSES

    @property
    def kind(self) -> str:
        """:data:`PLAN` or :data:`COVERAGE` (from the stored request)."""
        return job_kind(self.request)


@dataclass(frozen=True)
class ArtifactRecord:
    """A file stored for a part or a plan: path relative to the data folder."""

    subject: str
    name: str
    path: str
    media_type: str
    size: int
    sha256: str
    created_at: float


@dataclass(frozen=True)
class NewJob:
    """What the API hands the store to queue a job."""

    owner: str
    part_id: str
    request: dict[str, Any]
    request_hash: str
    idempotency_key: str | None = None
    id: str = field(default_factory=new_job_id)


class JobStore(abc.ABC):
    """Persistent metadata of parts, jobs and artifacts, shared by API, executor and workers."""

    # -- lifecycle
    @abc.abstractmethod
    def create_schema(self) -> None:
        """Create the tables if they do not exist."""

    @abc.abstractmethod
    def ping(self) -> None:
        """Raise if the store cannot be reached."""

    @abc.abstractmethod
    def dispose(self) -> None:
        """Close connections."""

    # -- parts
    @abc.abstractmethod
    def add_part(self, part: PartRecord) -> tuple[PartRecord, bool]:
        """Insert ``part``; if its id exists, return the stored one. Returns (record, created)."""

    @abc.abstractmethod
    def get_part(self, part_id: str, owner: str | None = None) -> PartRecord | None:
        """The part, or None if absent or (when ``owner`` is given) owned by someone else."""

    # -- jobs
    @abc.abstractmethod
    def create_job(self, job: NewJob) -> tuple[JobRecord, bool]:
        """Queue ``job``. With an idempotency key already used by the owner, return the
        existing job when the request hash matches (created False), else raise
        :class:`IdempotencyConflict`."""

    def try_create_job(self, job: NewJob, wait: float = 0.0) -> tuple[JobRecord, bool] | None:
        """:meth:`create_job` if it needs no waiting (for a lock, the network) beyond ``wait``
        seconds of polling, as on a caller's event loop; None when it would: try again later,
        or call :meth:`create_job`. This default never tries."""
        return None

    @abc.abstractmethod
    def find_by_idempotency_key(self, owner: str, key: str) -> JobRecord | None:
        """The owner's job created with idempotency ``key``, or None."""

    @abc.abstractmethod
    def get_job(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        """The job, or None if absent or owned by someone else."""

    @abc.abstractmethod
    def get_statuses(self, job_ids: Iterable[str]) -> dict[str, tuple[str, int]]:
        """(status, attempts) of each given job id that exists."""

    @abc.abstractmethod
    def list_jobs(self, owner: str | None, statuses: Sequence[str] = (),
                  before_seq: int | None = None, limit: int = 50,
                  kind: str | None = None) -> list[JobRecord]:
        """Jobs newest first, optionally filtered by status and kind (:data:`PLAN`,
        :data:`COVERAGE`; by id prefix, ids of no known prefix count as plans), starting
        below ``before_seq``."""

    @abc.abstractmethod
    def claim_next(self, worker: str, worker_pid: int | None) -> JobRecord | None:
        """Atomically move the oldest queued job to running (attempt + 1) and return it."""

    @abc.abstractmethod
    def set_progress(self, job_id: str, attempt: int, fraction: float, stage: str) -> bool:
        """Record progress of a running attempt; False if the attempt no longer owns the job."""

    @abc.abstractmethod
    def finish(self, job_id: str, attempt: int, status: str, *, error_kind: str | None = None,
               error: str | None = None, stats: dict[str, Any] | None = None) -> bool:
        """Move a running attempt to a final state; False if it no longer owns the job."""

    @abc.abstractmethod
    def release(self, job_id: str, attempt: int, note: str) -> bool:
        """Put a running attempt back in the queue without counting it as lost (shutdown)."""

    @abc.abstractmethod
    def lose(self, job_id: str, attempt: int, reason: str, max_attempts: int) -> str | None:
        """A running attempt lost its worker: re-queue it, or fail it after ``max_attempts``
        lost attempts. Returns the new status, or None if the attempt no longer owned the job."""

    @abc.abstractmethod
    def cancel(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        """Cancel a queued or running job (no-op on final ones); the job after, or None."""

    @abc.abstractmethod
    def recover_interrupted(self, max_attempts: int) -> list[tuple[str, str]]:
        """After a crash: every job left running counts one lost attempt and is re-queued
        (or failed past the limit). Returns (job id, new status) pairs."""

    @abc.abstractmethod
    def count_by_status(self) -> dict[str, int]:
        """Number of jobs in each state (every state present, zeros included)."""

    # -- deletion, retention, quotas
    @abc.abstractmethod
    def delete_part(self, part_id: str, owner: str | None = None) -> tuple[str, list[str]]:
        """Delete a part and its artifact records unless a queued or running job uses it (as
        its part or an occluder). Returns ``("deleted", [])``, ``("missing", [])`` or
        ``("in_use", job_ids)``. The files are the caller's to remove."""

    @abc.abstractmethod
    def delete_job(self, job_id: str, owner: str | None = None) -> tuple[str, str | None]:
        """Delete a final job and its artifact records. Returns ``("deleted", None)``,
        ``("missing", None)`` or ``("in_use", status)`` for a queued or running one."""

    @abc.abstractmethod
    def expired(self, cutoff: float, limit: int = 500) -> tuple[list[str], list[str]]:
        """(job ids, part ids) past retention: final jobs that finished before ``cutoff``;
        parts created before it that no job created since names as its part."""

    @abc.abstractmethod
    def known_subjects(self, ids: Sequence[str]) -> set[str]:
        """Which of ``ids`` are the ids of a stored part or job."""

    @abc.abstractmethod
    def usage(self, owner: str) -> dict[str, int]:
        """The owner's ``parts``, their ``bytes`` (source files) and ``live_jobs`` (queued or
        running), for quotas."""

    # -- artifacts
    @abc.abstractmethod
    def put_artifact(self, artifact: ArtifactRecord) -> None:
        """Insert or replace the artifact (subject, name)."""

    @abc.abstractmethod
    def get_artifact(self, subject: str, name: str) -> ArtifactRecord | None:
        """The artifact (subject, name) or None."""

    # -- distributed executors (service.distributed) -----------------------------------------
    @abc.abstractmethod
    def claim(self, job_id: str, worker: str, worker_pid: int | None) -> JobRecord | None:
        """Start the next attempt of queued job ``job_id`` (compare-and-set queued -> running);
        None if it is not queued (running elsewhere, final, canceled, deleted)."""

    @abc.abstractmethod
    def heartbeat(self, job_id: str, attempt: int) -> bool:
        """Record that attempt ``attempt`` of ``job_id`` is alive; False if that attempt no
        longer runs (canceled, timed out, taken over): its worker must stop."""

    @abc.abstractmethod
    def stale_running(self, cutoff: float, limit: int = 100) -> list[JobRecord]:
        """Running jobs whose last heartbeat is older than ``cutoff`` (epoch seconds)."""

    @abc.abstractmethod
    def take_undispatched(self, limit: int = 100) -> list[str]:
        """Mark queued jobs never handed to the queue as dispatched now; returns their ids
        (each id to exactly one caller)."""

    @abc.abstractmethod
    def redispatch(self, before: float, limit: int) -> list[str]:
        """Mark up to ``limit`` queued jobs last dispatched before ``before`` as dispatched
        now (oldest first); returns their ids. For a queue that lost its messages."""

    @abc.abstractmethod
    def clear_dispatch(self, job_ids: Sequence[str]) -> None:
        """Mark queued jobs as not dispatched (their message could not be sent)."""

    @abc.abstractmethod
    def put_blob(self, subject: str, name: str, data: bytes) -> None:
        """Store the bytes of artifact (subject, name) in the database."""

    @abc.abstractmethod
    def get_blob(self, subject: str, name: str) -> bytes | None:
        """The bytes of artifact (subject, name) from the database, or None."""

    @abc.abstractmethod
    def blob_names(self, subject: str, prefix: str = "") -> list[str]:
        """The names of ``subject``'s stored bytes that start with ``prefix``."""

    @abc.abstractmethod
    def delete_blobs(self, subject: str, prefix: str = "") -> int:
        """Delete the stored bytes (and records) of ``subject``'s artifacts whose name starts
        with ``prefix``; returns how many."""



#: PostgreSQL advisory lock held while the schema is migrated ("visplan" in ASCII).
_MIGRATION_LOCK = 0x76697370_6C616E


def _now() -> float:
    return time.time()


def job_store_metadata(schema: str | None = None) -> sa.MetaData:
    """The tables of the job store (in ``schema``, when given). The database is built from
    the migrations in :mod:`service.migrations`; ``tests/service/test_service_migrations.py`` checks
    that they and these tables agree."""
    md = sa.MetaData(schema=schema)
    sa.Table(
        "visplan_parts", md,
        sa.Column("id", sa.String(64), primary_key=True),
        sa.Column("owner", sa.String(64), nullable=False, index=True),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("filename", sa.String(255)),
        sa.Column("format", sa.String(16), nullable=False),
        sa.Column("units", sa.String(32)),
        sa.Column("size_bytes", sa.BigInteger, nullable=False),
        sa.Column("triangle_count", sa.Integer, nullable=False),
        sa.Column("vertex_count", sa.Integer, nullable=False),
        sa.Column("face_count", sa.Integer, nullable=False),
        sa.Column("bounds", sa.Text, nullable=False),
        sa.Column("watertight", sa.Boolean, nullable=False),
        sa.Column("created_at", sa.Double, nullable=False),
    )
    sa.Table(
        "visplan_jobs", md,
        sa.Column("seq", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("id", sa.String(32), nullable=False, unique=True),
        sa.Column("owner", sa.String(64), nullable=False),
        sa.Column("part_id", sa.String(64), nullable=False),
        sa.Column("request", sa.Text, nullable=False),
        sa.Column("request_hash", sa.String(64), nullable=False),
        sa.Column("idempotency_key", sa.String(255)),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("stage", sa.String(64), nullable=False, default="queued"),
        sa.Column("fraction", sa.Double, nullable=False, default=0.0),
        sa.Column("attempts", sa.Integer, nullable=False, default=0),
        sa.Column("lost_attempts", sa.Integer, nullable=False, default=0),
        sa.Column("worker", sa.String(128)),
        sa.Column("worker_pid", sa.Integer),
        sa.Column("error_kind", sa.String(64)),
        sa.Column("error", sa.Text),
        sa.Column("notes", sa.Text, nullable=False, default="[]"),
        sa.Column("stats", sa.Text, nullable=False, default="{}"),
        sa.Column("created_at", sa.Double, nullable=False),
        sa.Column("started_at", sa.Double),
        sa.Column("finished_at", sa.Double),
        sa.Column("updated_at", sa.Double, nullable=False),
        sa.Column("heartbeat_at", sa.Double),
        sa.Column("dispatched_at", sa.Double),
        sa.UniqueConstraint("owner", "idempotency_key", name="uq_visplan_jobs_idem"),
        sa.Index("ix_visplan_jobs_status_seq", "status", "seq"),
        sa.Index("ix_visplan_jobs_owner_seq", "owner", "seq"),
    )
    sa.Table(
        "visplan_artifacts", md,
        sa.Column("subject", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(64), primary_key=True),
        sa.Column("path", sa.Text, nullable=False),
        sa.Column("media_type", sa.String(128), nullable=False),
        sa.Column("size", sa.BigInteger, nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("created_at", sa.Double, nullable=False),
    )
    sa.Table(
        "visplan_blobs", md,
        sa.Column("subject", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(64), primary_key=True),
        sa.Column("data", sa.LargeBinary, nullable=False),
    )
    return md


#: the columns :meth:`SqlJobStore.create_job` sets (the others start NULL)
_NEW_JOB_COLUMNS = ("id", "owner", "part_id", "request", "request_hash", "idempotency_key",
                    "status", "stage", "fraction", "attempts", "lost_attempts", "notes",
                    "stats", "created_at", "updated_at")

#: a result row by column name: SQLAlchemy's ``row._mapping`` or a raw ``sqlite3.Row``
_Row = Mapping[str, Any] | sqlite3.Row


def _sqlite_file(url: str) -> str | None:
    """The file of a plain ``sqlite:///path`` URL (None for an in-memory database, a URL
    with query options, or another driver's)."""
    u = sa.engine.make_url(url)
    if u.drivername not in ("sqlite", "sqlite+pysqlite") or u.query:
        return None
    db = u.database or ""
    if db in ("", ":memory:") or db.startswith("file:"):
        return None
    return db


#: the waits (s) between a SQLite writer's attempts at the database's writer lock
_LOCK_RETRY = (0.0002, 0.0005, 0.001, 0.002)
_T = TypeVar("_T")
#: the primary key of the artifacts and blobs tables
_KEY = ("subject", "name")


def _retry_locked(run: Callable[[], _T], timeout: float = 30.0) -> _T:
    """``run()``, called again while it fails on SQLite's writer lock ("database is
    locked"), after waits of :data:`_LOCK_RETRY` (then its last), for up to ``timeout``
    seconds; then the error is raised."""
    deadline = time.monotonic() + timeout
    for attempt in itertools.count():
        try:
            return run()
        except sqlite3.OperationalError as e:
            if "locked" not in str(e) or time.monotonic() > deadline:
                raise
        time.sleep(_LOCK_RETRY[min(attempt, len(_LOCK_RETRY) - 1)])
    raise AssertionError("unreachable")  # pragma: no cover


def _begin_immediate(dbapi_conn: Any, timeout: float = 30.0) -> None:
    """Start a write transaction on a SQLite connection (BEGIN IMMEDIATE), polling for the
    database's writer lock every 2 ms at most, for up to ``timeout`` seconds.

    SQLite's own busy handler sleeps 1, 2, 5, 10, 15, 20, 25 ... 100 ms between attempts, and
    a sleeper misses the lock when other writers take it in between: with the workers'
    writes (each well under a millisecond), an API insert waited up to 100 ms. Polling
    takes the lock within a millisecond of its release. The busy timeout is off meanwhile
    (each attempt fails at once) and back on for the transaction.
    """
    dbapi_conn.execute("PRAGMA busy_timeout=0")
    try:
        _retry_locked(lambda: dbapi_conn.execute("BEGIN IMMEDIATE"), timeout)
    finally:
        dbapi_conn.execute("PRAGMA busy_timeout=30000")


def _qualified(table: str, schema: str | None) -> str:
    return f"{schema}.{table}" if schema else table


class SqlJobStore(JobStore):
    """:class:`JobStore` on SQLAlchemy Core.

    Parameters
    ----------
    url : str
        SQLAlchemy URL: ``sqlite:///path/visplan.db`` (WAL mode, busy timeout) or
        ``postgresql+psycopg://user@host/db``.
    schema : str, optional
        Database schema of the tables (PostgreSQL); created if missing.
    """

    def __init__(self, url: str, schema: str | None = None, *, pool_size: int = 8) -> None:
        self.url = url
        self.schema = schema
        self.is_sqlite = url.startswith("sqlite")
        if self.is_sqlite:
            self.engine: Engine = sa.create_engine(
                url, connect_args={"timeout": 30, "check_same_thread": False},
                pool_size=pool_size, max_overflow=2 * pool_size, pool_pre_ping=False)

            @sa.event.listens_for(self.engine, "connect")
            def _pragmas(dbapi_conn: Any, _record: Any) -> None:  # pragma: no cover - trivial
                cur = dbapi_conn.cursor()
                cur.execute("PRAGMA journal_mode=WAL")
                cur.execute("PRAGMA synchronous=NORMAL")
                cur.execute("PRAGMA busy_timeout=30000")
                cur.close()
        else:
            self.engine = sa.create_engine(url, pool_size=pool_size, max_overflow=2 * pool_size,
                                           pool_pre_ping=True)
        md = job_store_metadata(schema)
        self.parts = md.tables[_qualified("visplan_parts", schema)]
        self.jobs = md.tables[_qualified("visplan_jobs", schema)]
        self.artifacts = md.tables[_qualified("visplan_artifacts", schema)]
        self.blobs = md.tables[_qualified("visplan_blobs", schema)]
        self.metadata = md
        # SQLite has one writer at a time and makes the others sleep and retry (up to 100 ms
        # a time): this process's writers queue on a lock instead
        self._write_lock = threading.Lock() if self.is_sqlite else None
        j, p = self.jobs, self.parts
        self._job_by_id = sa.select(j).where(j.c.id == sa.bindparam("id"))
        self._job_by_id_owner = self._job_by_id.where(j.c.owner == sa.bindparam("owner"))
        self._part_by_id = sa.select(p).where(p.c.id == sa.bindparam("id"))
        self._part_by_id_owner = self._part_by_id.where(p.c.owner == sa.bindparam("owner"))
        self._job_by_key = sa.select(j).where(j.c.owner == sa.bindparam("owner"),
                                              j.c.idempotency_key == sa.bindparam("key"))
        # The API's most frequent reads (a job or part by id, a job by idempotency key) on
        # a SQLite file skip SQLAlchemy: a raw sqlite3 connection per thread, in autocommit
        # (every read sees the last commit, as a pooled connection's would), its statements
        # prepared once (sqlite3's statement cache). Measured on a status poll: the pooled
        # connection's checkout and SQLAlchemy's execution context cost more than the read.
        self._raw_path = _sqlite_file(url) if self.is_sqlite and schema is None else None
        self._raw_local = threading.local()
        self._raw_conns: list[sqlite3.Connection] = []
        self._raw_lock = threading.Lock()
        self._raw_generation = 0
        jc = ", ".join(c.name for c in j.columns)
        pc = ", ".join(c.name for c in p.columns)
        self._raw_sql = {
            "job": f"SELECT {jc} FROM {j.name} WHERE id = ?",
            "job_owner": f"SELECT {jc} FROM {j.name} WHERE id = ? AND owner = ?",
            "job_key": f"SELECT {jc} FROM {j.name} WHERE owner = ? AND idempotency_key = ?",
            "part": f"SELECT {pc} FROM {p.name} WHERE id = ?",
            "part_owner": f"SELECT {pc} FROM {p.name} WHERE id = ? AND owner = ?",
            "insert_job": f"INSERT INTO {j.name} ({', '.join(_NEW_JOB_COLUMNS)}) VALUES "
                          f"({', '.join(':' + c for c in _NEW_JOB_COLUMNS)})",
            "oldest_queued": f"SELECT id FROM {j.name} WHERE status = ? ORDER BY seq LIMIT 1",
            "claim": f"UPDATE {j.name} SET status = ?, attempts = attempts + 1, "
                     f"stage = 'starting', fraction = 0.0, worker = ?, worker_pid = ?, "
                     f"started_at = ?, updated_at = ?, heartbeat_at = ? "
                     f"WHERE id = ? AND status = ?",
        }
        for t in (self.artifacts, self.blobs):
            cols = [c.name for c in t.columns]
            self._raw_sql[f"replace_{t.name}"] = (
                f"INSERT INTO {t.name} ({', '.join(cols)}) VALUES "
                f"({', '.join(':' + c for c in cols)}) ON CONFLICT (subject, name) DO UPDATE "
                f"SET {', '.join(f'{c} = excluded.{c}' for c in cols if c not in _KEY)}")

    def _raw_one(self, name: str, params: tuple[Any, ...]) -> sqlite3.Row | None:
        """The first row of raw read ``name`` (:attr:`_raw_sql`) on this thread's read
        connection; only when :attr:`_raw_path` is set."""
        row: sqlite3.Row | None = self._raw_connection("reader").execute(
            self._raw_sql[name], params).fetchone()
        return row

    def _raw_write(self, sql: str, params: Sequence[Any] | dict[str, Any]) -> int:
        """Run one data-changing statement on this thread's raw write connection, in
        autocommit, and return its row count; only when :attr:`_raw_path` is set. Polls for
        SQLite's writer lock (:func:`_retry_locked`), for up to 30 s.

        SQLite takes the writer lock, writes and commits inside the statement's one
        ``sqlite3_step``, which runs without the GIL: the lock is held ~0.1 ms. A
        transaction through SQLAlchemy held it from BEGIN to COMMIT across Python code,
        while its thread waited for the GIL or, in a worker at niceness 10, for a core:
        measured under the service benchmark's submit load, 1.5-2 ms at the median and up
        to 25 ms, and every submit in that time waited for it (``submit_job_async``)."""
        conn = self._raw_connection("writer")
        return _retry_locked(lambda: int(conn.execute(sql, params).rowcount))

    def _raw_connection(self, role: str) -> sqlite3.Connection:
        """This thread's raw connection of ``role``: ``reader`` (busy timeout 30 s) or
        ``writer`` (no busy timeout, no WAL checkpoints), opened on first use."""
        local = self._raw_local
        if getattr(local, "generation", None) != self._raw_generation:
            local.__dict__.clear()
            local.generation = self._raw_generation
        conn: sqlite3.Connection | None = getattr(local, role, None)
        if conn is None:
            assert self._raw_path is not None
            conn = sqlite3.connect(self._raw_path, timeout=30, isolation_level=None,
                                   check_same_thread=False)
            conn.row_factory = sqlite3.Row
            if role == "writer":  # and as the engine's connections: no fsync per commit
                conn.execute("PRAGMA busy_timeout=0")
                conn.execute("PRAGMA wal_autocheckpoint=0")
                conn.execute("PRAGMA synchronous=NORMAL")
            else:
                conn.execute("PRAGMA busy_timeout=30000")
            with self._raw_lock:
                self._raw_conns.append(conn)
            setattr(local, role, conn)
        return conn

    @contextlib.contextmanager
    def _begin(self, immediate: bool = True) -> Iterator[sa.Connection]:
        """A write transaction (``engine.begin()``), one at a time in this process on SQLite;
        there it starts with SQLite's writer lock (BEGIN IMMEDIATE, unless not
        ``immediate``), taken by :func:`_begin_immediate`."""
        if self._write_lock is None:
            with self.engine.begin() as c:
                yield c
            return
        with self._write_lock, self.engine.begin() as c:
            if immediate:
                _begin_immediate(c.connection.dbapi_connection)
            yield c

    # -- lifecycle -------------------------------------------------------------------------
    def create_schema(self) -> None:
        """Create or upgrade the tables: the Alembic migrations of :mod:`service.migrations`
        up to the newest (a database made by ``create_all`` before them is adopted)."""
        from service.migrations import upgrade

        with self._begin(immediate=False) as c:
            if not self.is_sqlite:
                # one server at a time migrates; the others wait, then find nothing to do
                c.execute(sa.text("SELECT pg_advisory_xact_lock(:k)"), {"k": _MIGRATION_LOCK})
                if self.schema:
                    c.execute(sa.text(f'CREATE SCHEMA IF NOT EXISTS "{self.schema}"'))
            upgrade(c, self.schema)

    def drop_schema(self) -> None:
        """Drop the tables (and the schema, on PostgreSQL). For tests."""
        from service.migrations import VERSION_TABLE

        self.metadata.drop_all(self.engine)
        with self._begin(immediate=False) as c:
            if self.schema and not self.is_sqlite:
                c.execute(sa.text(f'DROP SCHEMA IF EXISTS "{self.schema}" CASCADE'))
            else:
                sa.Table(VERSION_TABLE, sa.MetaData(schema=self.schema)).drop(c, checkfirst=True)

    def ping(self) -> None:
        with self.engine.connect() as c:
            c.execute(sa.text("SELECT 1"))

    def dispose(self) -> None:
        self.engine.dispose()
        with self._raw_lock:
            conns, self._raw_conns = self._raw_conns, []
            self._raw_generation += 1  # every thread opens a new read connection
        for conn in conns:
            conn.close()

    # -- parts -----------------------------------------------------------------------------
    def _part(self, row: Any) -> PartRecord:
        return self._part_of(row._mapping)

    @staticmethod
    def _part_of(m: _Row) -> PartRecord:
        return PartRecord(id=m["id"], owner=m["owner"], sha256=m["sha256"],
                          filename=m["filename"], format=m["format"], units=m["units"],
                          size_bytes=int(m["size_bytes"]), triangle_count=int(m["triangle_count"]),
                          vertex_count=int(m["vertex_count"]), face_count=int(m["face_count"]),
                          bounds=json.loads(m["bounds"]), watertight=bool(m["watertight"]),
                          created_at=float(m["created_at"]))

    def add_part(self, part: PartRecord) -> tuple[PartRecord, bool]:
        values = dict(part.__dict__)
        values["bounds"] = json.dumps(part.bounds)
        try:
            with self._begin() as c:
                c.execute(self.parts.insert().values(**values))
            return part, True
        except IntegrityError:
            existing = self.get_part(part.id)
            if existing is None:  # pragma: no cover - deleted in between
                raise
            return existing, False

    def get_part(self, part_id: str, owner: str | None = None) -> PartRecord | None:
        if self._raw_path is not None:
            raw = (self._raw_one("part", (part_id,)) if owner is None
                   else self._raw_one("part_owner", (part_id, owner)))
            return None if raw is None else self._part_of(raw)
        q, params = (self._part_by_id, {"id": part_id}) if owner is None else (
            self._part_by_id_owner, {"id": part_id, "owner": owner})
        with self.engine.connect() as c:
            row = c.execute(q, params).first()
        return None if row is None else self._part(row)

    # -- jobs ------------------------------------------------------------------------------
    def _job(self, row: Any) -> JobRecord:
        return self._job_of(row._mapping)

    @staticmethod
    def _job_of(m: _Row) -> JobRecord:
        return JobRecord(
            seq=int(m["seq"]), id=m["id"], owner=m["owner"], part_id=m["part_id"],
            request=json.loads(m["request"]), request_hash=m["request_hash"],
            idempotency_key=m["idempotency_key"], status=m["status"], stage=m["stage"],
            fraction=float(m["fraction"]), attempts=int(m["attempts"]),
            lost_attempts=int(m["lost_attempts"]), worker=m["worker"], worker_pid=m["worker_pid"],
            error_kind=m["error_kind"], error=m["error"], notes=json.loads(m["notes"] or "[]"),
            stats=json.loads(m["stats"] or "{}"), created_at=float(m["created_at"]),
            started_at=m["started_at"], finished_at=m["finished_at"],
            updated_at=float(m["updated_at"]), heartbeat_at=m["heartbeat_at"],
            dispatched_at=m["dispatched_at"])

    @staticmethod
    def _new_job_values(job: NewJob) -> dict[str, Any]:
        now = _now()
        return dict(id=job.id, owner=job.owner, part_id=job.part_id,
                    request=json.dumps(job.request, sort_keys=True),
                    request_hash=job.request_hash, idempotency_key=job.idempotency_key,
                    status=QUEUED, stage="queued", fraction=0.0, attempts=0, lost_attempts=0,
                    notes="[]", stats="{}", created_at=now, updated_at=now)

    def try_create_job(self, job: NewJob, wait: float = 0.0) -> tuple[JobRecord, bool] | None:
        # On a SQLite file: the insert on this thread's raw write connection, if SQLite's
        # writer lock is free within ``wait`` s (BEGIN IMMEDIATE polled every 0.1 ms, no busy
        # timeout), else None. The API calls it on its event loop: the insert and commit take
        # ~0.1 ms, less than the threadpool round trip of create_job (15 % of a submit). It
        # does not wait for this process's writer lock (_begin's): a thread holding that one
        # may still be waiting for the GIL, which the event loop holds, before it takes
        # SQLite's; SQLite's lock alone orders the writes. The polling sleeps release the
        # GIL, so such a thread (the executor's supervisor claiming a job) can finish its
        # transaction. The connection never checkpoints the WAL (wal_autocheckpoint=0),
        # which could take milliseconds; the other connections' commits do.
        if self._raw_path is None:
            return None
        conn = self._raw_connection("writer")
        deadline = time.monotonic() + wait
        while True:
            try:
                conn.execute("BEGIN IMMEDIATE")
                break
            except sqlite3.OperationalError:  # another connection is writing
                if time.monotonic() >= deadline:
                    return None
            time.sleep(0.0001)
        try:
            conn.execute(self._raw_sql["insert_job"], self._new_job_values(job))
            conn.execute("COMMIT")
        except sqlite3.IntegrityError:
            conn.execute("ROLLBACK")
            if job.idempotency_key is None:  # the id collided
                raise
            return self._existing_for(job), False
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        rec = self.get_job(job.id)
        assert rec is not None
        return rec, True

    def _existing_for(self, job: NewJob) -> JobRecord:
        """The job the owner made with ``job``'s idempotency key, whose insert failed on
        it; :class:`IdempotencyConflict` if that job's request differs."""
        assert job.idempotency_key is not None
        existing = self.find_by_idempotency_key(job.owner, job.idempotency_key)
        if existing is None:  # pragma: no cover - the id collided, not the key
            raise RuntimeError(f"job {job.id} could not be stored")
        if existing.request_hash != job.request_hash:
            raise IdempotencyConflict(existing.id) from None
        return existing

    def create_job(self, job: NewJob) -> tuple[JobRecord, bool]:
        values = self._new_job_values(job)
        try:
            with self._begin() as c:
                c.execute(self.jobs.insert(), values)
        except IntegrityError:
            if job.idempotency_key is None:
                raise
            q = sa.select(self.jobs).where(self.jobs.c.owner == job.owner,
                                           self.jobs.c.idempotency_key == job.idempotency_key)
            with self.engine.connect() as c:
                row = c.execute(q).first()
            if row is None:  # pragma: no cover - the id collided, not the key
                raise
            existing = self._job(row)
            if existing.request_hash != job.request_hash:
                raise IdempotencyConflict(existing.id) from None
            return existing, False
        rec = self.get_job(job.id)
        assert rec is not None
        return rec, True

    def find_by_idempotency_key(self, owner: str, key: str) -> JobRecord | None:
        if self._raw_path is not None:
            raw = self._raw_one("job_key", (owner, key))
            return None if raw is None else self._job_of(raw)
        with self.engine.connect() as c:
            row = c.execute(self._job_by_key, {"owner": owner, "key": key}).first()
        return None if row is None else self._job(row)

    def get_job(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        # the statements are built once: a status poll is the API's most frequent call, and
        # building the expression (and its cache key) cost more than running it
        if self._raw_path is not None:
            raw = (self._raw_one("job", (job_id,)) if owner is None
                   else self._raw_one("job_owner", (job_id, owner)))
            return None if raw is None else self._job_of(raw)
        q, params = (self._job_by_id, {"id": job_id}) if owner is None else (
            self._job_by_id_owner, {"id": job_id, "owner": owner})
        with self.engine.connect() as c:
            row = c.execute(q, params).first()
        return None if row is None else self._job(row)

    def get_statuses(self, job_ids: Iterable[str]) -> dict[str, tuple[str, int]]:
        ids = list(job_ids)
        if not ids:
            return {}
        q = sa.select(self.jobs.c.id, self.jobs.c.status, self.jobs.c.attempts).where(
            self.jobs.c.id.in_(ids))
        with self.engine.connect() as c:
            return {r.id: (r.status, int(r.attempts)) for r in c.execute(q)}

    def list_jobs(self, owner: str | None, statuses: Sequence[str] = (),
                  before_seq: int | None = None, limit: int = 50,
                  kind: str | None = None) -> list[JobRecord]:
        q = sa.select(self.jobs)
        if kind is not None:
            others = [self.jobs.c.id.startswith(p, autoescape=True)
                      for k, p in JOB_ID_PREFIXES.items() if k != PLAN]
            if kind == PLAN:
                q = q.where(~sa.or_(*others))
            else:
                q = q.where(self.jobs.c.id.startswith(JOB_ID_PREFIXES[kind], autoescape=True))
        if owner is not None:
            q = q.where(self.jobs.c.owner == owner)
        if statuses:
            q = q.where(self.jobs.c.status.in_(list(statuses)))
        if before_seq is not None:
            q = q.where(self.jobs.c.seq < before_seq)
        q = q.order_by(self.jobs.c.seq.desc()).limit(limit)
        with self.engine.connect() as c:
            return [self._job(r) for r in c.execute(q)]

    def claim_next(self, worker: str, worker_pid: int | None) -> JobRecord | None:
        if self._raw_path is not None:
            # the oldest queued job, then its claim by a compare-and-set on its status: one
            # statement each, so the writer lock is held only inside the update's step
            for _ in range(5):
                first = self._raw_one("oldest_queued", (QUEUED,))
                if first is None:
                    return None
                now = _now()
                if self._raw_write(self._raw_sql["claim"], (
                        RUNNING, worker, worker_pid, now, now, now, first["id"], QUEUED)) == 1:
                    return self.get_job(first["id"])
            return None  # pragma: no cover - lost every race; the next tick will try again
        j = self.jobs
        for _ in range(5):
            oldest = (sa.select(sa.func.min(j.c.seq)).where(j.c.status == QUEUED)
                      .scalar_subquery())
            now = _now()
            stmt = (sa.update(j).where(j.c.seq == oldest, j.c.status == QUEUED)
                    .values(status=RUNNING, attempts=j.c.attempts + 1, stage="starting",
                            fraction=0.0, worker=worker, worker_pid=worker_pid,
                            started_at=now, updated_at=now, heartbeat_at=now)
                    .returning(j.c.id))
            with self._begin() as c:
                row = c.execute(stmt).first()
                if row is None:
                    any_queued = c.execute(
                        sa.select(j.c.seq).where(j.c.status == QUEUED).limit(1)).first()
            if row is not None:
                return self.get_job(row.id)
            if any_queued is None:
                return None
        return None  # pragma: no cover - lost every race; the next tick will try again

    def _cas(self, job_id: str, attempt: int | None, from_status: Sequence[str],
             **values: Any) -> bool:
        j = self.jobs
        values.setdefault("updated_at", _now())
        if self._raw_path is not None:  # one statement: see _raw_write
            cols = list(values)
            unknown = [c for c in cols if c not in j.c]
            if unknown:
                raise ValueError(f"no such job columns: {unknown}")
            sql = (f"UPDATE {j.name} SET {', '.join(f'{c} = ?' for c in cols)} WHERE id = ? "
                   f"AND status IN ({', '.join('?' * len(from_status))})")
            params = [values[c] for c in cols] + [job_id, *from_status]
            if attempt is not None:
                sql += " AND attempts = ?"
                params.append(attempt)
            return self._raw_write(sql, params) == 1
        q = sa.update(j).where(j.c.id == job_id, j.c.status.in_(list(from_status)))
        if attempt is not None:
            q = q.where(j.c.attempts == attempt)
        with self._begin() as c:
            return c.execute(q.values(**values)).rowcount == 1

    def set_progress(self, job_id: str, attempt: int, fraction: float, stage: str) -> bool:
        fraction = min(max(float(fraction), 0.0), 1.0)
        return self._cas(job_id, attempt, (RUNNING,), fraction=fraction, stage=stage[:64],
                         heartbeat_at=_now())

    def finish(self, job_id: str, attempt: int, status: str, *, error_kind: str | None = None,
               error: str | None = None, stats: dict[str, Any] | None = None) -> bool:
        if status not in FINAL_STATUSES:
            raise ValueError(f"{status!r} is not a final status")
        values: dict[str, Any] = dict(status=status, finished_at=_now(), error_kind=error_kind,
                                      error=error)
        if status == SUCCEEDED:
            values.update(fraction=1.0, stage="done")
        if stats is not None:
            values["stats"] = json.dumps(stats)
        return self._cas(job_id, attempt, (RUNNING,), **values)

    def _append_note(self, job: JobRecord, note: str) -> str:
        return json.dumps((job.notes + [note])[-20:])

    def release(self, job_id: str, attempt: int, note: str) -> bool:
        job = self.get_job(job_id)
        if job is None or job.status != RUNNING or job.attempts != attempt:
            return False
        return self._cas(job_id, attempt, (RUNNING,), status=QUEUED, stage="queued",
                         fraction=0.0, worker=None, worker_pid=None, dispatched_at=None,
                         notes=self._append_note(job, note))

    def lose(self, job_id: str, attempt: int, reason: str, max_attempts: int) -> str | None:
        job = self.get_job(job_id)
        if job is None or job.status != RUNNING or job.attempts != attempt:
            return None
        lost = job.lost_attempts + 1
        if lost >= max_attempts:
            msg = (f"{reason}; the job lost its worker {lost} time(s), the limit is "
                   f"{max_attempts}. A job that repeatedly kills its worker usually needs more "
                   f"memory than the server has: try a smaller workspace or part.")
            ok = self._cas(job_id, attempt, (RUNNING,), status=FAILED, error_kind="worker_lost",
                           error=msg, lost_attempts=lost, finished_at=_now(), worker_pid=None,
                           notes=self._append_note(job, f"attempt {attempt}: {reason}"))
            return FAILED if ok else None
        ok = self._cas(job_id, attempt, (RUNNING,), status=QUEUED, stage="queued (retry)",
                       fraction=0.0, lost_attempts=lost, worker=None, worker_pid=None,
                       dispatched_at=None,
                       notes=self._append_note(job, f"attempt {attempt}: {reason}; retrying"))
        return QUEUED if ok else None

    def cancel(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        job = self.get_job(job_id, owner)
        if job is None:
            return None
        if not job.final:
            self._cas(job_id, None, (QUEUED, RUNNING), status=CANCELED, stage="canceled",
                      finished_at=_now(), error_kind=None, error=None)
        return self.get_job(job_id)

    def recover_interrupted(self, max_attempts: int) -> list[tuple[str, str]]:
        q = sa.select(self.jobs).where(self.jobs.c.status == RUNNING)
        with self.engine.connect() as c:
            rows = [self._job(r) for r in c.execute(q)]
        out = []
        for job in rows:
            new = self.lose(job.id, job.attempts, "the server stopped while the job was running",
                            max_attempts)
            if new is not None:
                out.append((job.id, new))
        return out

    def count_by_status(self) -> dict[str, int]:
        q = sa.select(self.jobs.c.status, sa.func.count()).group_by(self.jobs.c.status)
        counts = {s: 0 for s in STATUSES}
        with self.engine.connect() as c:
            for status, n in c.execute(q):
                counts[status] = int(n)
        return counts

    # -- deletion, retention, quotas -----------------------------------------------------------
    def _users_of_part(self, c: Any, part_id: str, owner: str) -> list[str]:
        j = self.jobs
        q = sa.select(j.c.id, j.c.part_id, j.c.request).where(
            j.c.owner == owner, j.c.status.in_([QUEUED, RUNNING]))
        users = []
        for row in c.execute(q):
            occ = json.loads(row.request).get("occluder_part_ids") or ()
            if row.part_id == part_id or part_id in occ:
                users.append(row.id)
        return users

    def delete_part(self, part_id: str, owner: str | None = None) -> tuple[str, list[str]]:
        p, a = self.parts, self.artifacts
        with self._begin() as c:
            q = sa.select(p.c.owner).where(p.c.id == part_id)
            if owner is not None:
                q = q.where(p.c.owner == owner)
            row = c.execute(q).first()
            if row is None:
                return "missing", []
            users = self._users_of_part(c, part_id, row.owner)
            if users:
                return "in_use", users
            c.execute(sa.delete(p).where(p.c.id == part_id))
            c.execute(sa.delete(a).where(a.c.subject == part_id))
            c.execute(sa.delete(self.blobs).where(self.blobs.c.subject == part_id))
        return "deleted", []

    def delete_job(self, job_id: str, owner: str | None = None) -> tuple[str, str | None]:
        j, a = self.jobs, self.artifacts
        with self._begin() as c:
            q = sa.delete(j).where(j.c.id == job_id, j.c.status.in_(list(FINAL_STATUSES)))
            if owner is not None:
                q = q.where(j.c.owner == owner)
            if c.execute(q).rowcount == 1:
                c.execute(sa.delete(a).where(a.c.subject == job_id))
                c.execute(sa.delete(self.blobs).where(self.blobs.c.subject == job_id))
                return "deleted", None
        job = self.get_job(job_id, owner)
        if job is None:
            return "missing", None
        return "in_use", job.status

    def expired(self, cutoff: float, limit: int = 500) -> tuple[list[str], list[str]]:
        j, p = self.jobs, self.parts
        finished = sa.func.coalesce(j.c.finished_at, j.c.updated_at)
        jq = (sa.select(j.c.id).where(j.c.status.in_(list(FINAL_STATUSES)), finished < cutoff)
              .order_by(j.c.seq).limit(limit))
        recent = sa.select(j.c.id).where(j.c.part_id == p.c.id, j.c.created_at >= cutoff)
        pq = (sa.select(p.c.id).where(p.c.created_at < cutoff, ~sa.exists(recent))
              .order_by(p.c.created_at).limit(limit))
        with self.engine.connect() as c:
            return [r.id for r in c.execute(jq)], [r.id for r in c.execute(pq)]

    def known_subjects(self, ids: Sequence[str]) -> set[str]:
        ids = list(ids)
        out: set[str] = set()
        with self.engine.connect() as c:
            for i in range(0, len(ids), 500):
                chunk = ids[i:i + 500]
                out |= {r.id for r in c.execute(
                    sa.select(self.parts.c.id).where(self.parts.c.id.in_(chunk)))}
                out |= {r.id for r in c.execute(
                    sa.select(self.jobs.c.id).where(self.jobs.c.id.in_(chunk)))}
        return out

    def usage(self, owner: str) -> dict[str, int]:
        p, j = self.parts, self.jobs
        with self.engine.connect() as c:
            n, size = c.execute(sa.select(sa.func.count(), sa.func.coalesce(
                sa.func.sum(p.c.size_bytes), 0)).where(p.c.owner == owner)).one()
            live = c.execute(sa.select(sa.func.count()).where(
                j.c.owner == owner, j.c.status.in_([QUEUED, RUNNING]))).scalar_one()
        return {"parts": int(n), "bytes": int(size), "live_jobs": int(live)}

    # -- artifacts -------------------------------------------------------------------------
    def put_artifact(self, artifact: ArtifactRecord) -> None:
        self._replace(self.artifacts, dict(artifact.__dict__), "record artifact")

    def get_artifact(self, subject: str, name: str) -> ArtifactRecord | None:
        a = self.artifacts
        with self.engine.connect() as c:
            row = c.execute(sa.select(a).where(a.c.subject == subject, a.c.name == name)).first()
        if row is None:
            return None
        m = row._mapping
        return ArtifactRecord(subject=m["subject"], name=m["name"], path=m["path"],
                              media_type=m["media_type"], size=int(m["size"]),
                              sha256=m["sha256"], created_at=float(m["created_at"]))

    # -- distributed executors -----------------------------------------------------------------
    def claim(self, job_id: str, worker: str, worker_pid: int | None) -> JobRecord | None:
        j = self.jobs
        now = _now()
        stmt = (sa.update(j).where(j.c.id == job_id, j.c.status == QUEUED)
                .values(status=RUNNING, attempts=j.c.attempts + 1, stage="starting",
                        fraction=0.0, worker=worker, worker_pid=worker_pid, started_at=now,
                        updated_at=now, heartbeat_at=now))
        with self._begin() as c:
            if c.execute(stmt).rowcount != 1:
                return None
        return self.get_job(job_id)

    def heartbeat(self, job_id: str, attempt: int) -> bool:
        j = self.jobs
        q = (sa.update(j).where(j.c.id == job_id, j.c.status == RUNNING, j.c.attempts == attempt)
             .values(heartbeat_at=_now()))
        with self._begin() as c:
            return c.execute(q).rowcount == 1

    def stale_running(self, cutoff: float, limit: int = 100) -> list[JobRecord]:
        j = self.jobs
        seen = sa.func.coalesce(j.c.heartbeat_at, j.c.started_at, j.c.updated_at)
        q = (sa.select(j).where(j.c.status == RUNNING, seen < cutoff).order_by(j.c.seq)
             .limit(limit))
        with self.engine.connect() as c:
            return [self._job(r) for r in c.execute(q)]

    def _mark_dispatched(self, where: Any, limit: int) -> list[str]:
        j = self.jobs
        q = sa.select(j.c.id).where(j.c.status == QUEUED, where).order_by(j.c.seq).limit(limit)
        out = []
        with self.engine.connect() as c:
            ids = [r.id for r in c.execute(q)]
        for job_id in ids:
            # one caller wins each job: the update is conditional on what was read
            upd = sa.update(j).where(j.c.id == job_id, j.c.status == QUEUED, where).values(
                dispatched_at=_now())
            with self._begin() as c:
                if c.execute(upd).rowcount == 1:
                    out.append(job_id)
        return out

    def take_undispatched(self, limit: int = 100) -> list[str]:
        return self._mark_dispatched(self.jobs.c.dispatched_at.is_(None), limit)

    def redispatch(self, before: float, limit: int) -> list[str]:
        if limit <= 0:
            return []
        return self._mark_dispatched(self.jobs.c.dispatched_at < before, limit)

    def clear_dispatch(self, job_ids: Sequence[str]) -> None:
        if not job_ids:
            return
        j = self.jobs
        with self._begin() as c:
            c.execute(sa.update(j).where(j.c.id.in_(list(job_ids)), j.c.status == QUEUED)
                      .values(dispatched_at=None))

    def put_blob(self, subject: str, name: str, data: bytes) -> None:
        self._replace(self.blobs, dict(subject=subject, name=name, data=bytes(data)),
                      "store the bytes of")

    def _replace(self, table: sa.Table, row: dict[str, Any], what: str) -> None:
        """Put ``row`` in ``table`` (artifacts or blobs, keyed by subject and name) in place
        of the row with its key, retrying when a concurrent writer of that key wins."""
        if self._raw_path is not None:  # one upsert: see _raw_write
            self._raw_write(self._raw_sql[f"replace_{table.name}"], row)
            return
        for _ in range(3):
            try:
                with self._begin() as c:
                    c.execute(sa.delete(table).where(table.c.subject == row["subject"],
                                                     table.c.name == row["name"]))
                    c.execute(table.insert().values(**row))
                return
            except IntegrityError:  # a concurrent writer of the same key won: retry
                continue
        raise RuntimeError(f"could not {what} {row['subject']}/{row['name']}")

    def get_blob(self, subject: str, name: str) -> bytes | None:
        b = self.blobs
        with self.engine.connect() as c:
            row = c.execute(sa.select(b.c.data).where(b.c.subject == subject,
                                                      b.c.name == name)).first()
        return None if row is None else bytes(row.data)

    def blob_names(self, subject: str, prefix: str = "") -> list[str]:
        b = self.blobs
        with self.engine.connect() as c:
            return sorted(r.name for r in c.execute(sa.select(b.c.name).where(
                b.c.subject == subject, b.c.name.startswith(prefix))))

    def delete_blobs(self, subject: str, prefix: str = "") -> int:
        a, b = self.artifacts, self.blobs
        with self._begin() as c:
            c.execute(sa.delete(a).where(a.c.subject == subject, a.c.name.startswith(prefix)))
            return int(c.execute(sa.delete(b).where(b.c.subject == subject,
                                                    b.c.name.startswith(prefix))).rowcount)
