"""The job store on SQLite (WAL) and on the local PostgreSQL (a unique schema per run, dropped
afterwards), the atomic artifact writes, and one whole job through a server whose store is
PostgreSQL (VISPLAN_DATABASE_URL)."""

from __future__ import annotations

import os
import sqlite3
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Iterator

import httpx
import pytest
import sqlalchemy as sa

import planner.scenes
from planner.io import files as atomic_files
from service.artifacts import ArtifactStore
from service.store import (
    CANCELED,
    FAILED,
    QUEUED,
    RUNNING,
    SUCCEEDED,
    ArtifactRecord,
    IdempotencyConflict,
    NewJob,
    PartRecord,
    SqlJobStore,
    _sqlite_file,
)
from service.testing import ServerProcess
from tests.service.helpers import PG_URL, drop_pg_schema, part_record, wait_final


def _pg_store() -> SqlJobStore:
    schema = "visplan_test_" + uuid.uuid4().hex[:10]
    return SqlJobStore(PG_URL, schema=schema)


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[SqlJobStore]:
    s = SqlJobStore(f"sqlite:///{tmp_path / 'jobs.db'}") if request.param == "sqlite" else _pg_store()
    s.create_schema()
    try:
        yield s
    finally:
        s.drop_schema()
        s.dispose()


def new_job(owner: str = "", key: str | None = None, digest: str = "h1") -> NewJob:
    return NewJob(owner=owner, part_id="prt_x", request={"part_id": "prt_x"},
                  request_hash=digest, idempotency_key=key)


def test_sqlite_is_in_wal_mode(tmp_path: Path) -> None:
    s = SqlJobStore(f"sqlite:///{tmp_path / 'w.db'}")
    s.create_schema()
    with s.engine.connect() as c:
        assert c.execute(sa.text("PRAGMA journal_mode")).scalar() == "wal"
    s.dispose()



def test_raw_sqlite_reads_equal_sqlalchemy_reads(tmp_path: Path) -> None:
    """On a SQLite file, get_job, get_part and find_by_idempotency_key read through a raw
    sqlite3 connection per thread: every record equals the one SQLAlchemy reads, in every
    state, each read sees the last commit (also of another store, as a worker's), and the
    store still reads after dispose()."""
    url = f"sqlite:///{tmp_path / 'raw.db'}"
    s = SqlJobStore(url)
    s.create_schema()
    ref = SqlJobStore(url)
    assert s._raw_path is not None
    ref._raw_path = None  # the SQLAlchemy reads
    part = part_record("o")
    s.add_part(part)
    assert s.get_part(part.id) == ref.get_part(part.id) == part
    assert s.get_part(part.id, "o") == part and s.get_part(part.id, "x") is None
    job, _ = s.create_job(NewJob(owner="o", part_id=part.id, request={"b": 1, "a": [1.5]},
                                 request_hash="h", idempotency_key="k"))

    def same() -> None:
        a, b = s.get_job(job.id), ref.get_job(job.id)
        assert a == b and a is not None
        assert [type(v) for v in a.__dict__.values()] == [type(v) for v in b.__dict__.values()]
        assert s.find_by_idempotency_key("o", "k") == ref.find_by_idempotency_key("o", "k") == a
        assert s.get_job(job.id, "o") == a and s.get_job(job.id, "x") is None

    same()
    assert ref.claim_next("w", 7) is not None  # another store writes: s sees it at once
    same()
    assert ref.set_progress(job.id, 1, 0.5, "half")
    same()
    assert ref.finish(job.id, 1, FAILED, error_kind="invalid", error="no", stats={"a": 1.0})
    same()
    with ThreadPoolExecutor(4) as pool:  # one read connection per thread
        assert list(pool.map(lambda _: s.get_job(job.id), range(16))) == [s.get_job(job.id)] * 16
    s.dispose()
    assert s.get_job(job.id) == ref.get_job(job.id)
    # in-memory databases and URLs with options go through SQLAlchemy alone
    assert _sqlite_file("sqlite://") is None and _sqlite_file("sqlite:///:memory:") is None
    assert _sqlite_file(f"{url}?uri=true") is None
    s.dispose()
    ref.dispose()


def test_raw_sqlite_writes_equal_sqlalchemy_writes(tmp_path: Path) -> None:
    """On a SQLite file, the writes the workers and the supervisor make for every job (claim,
    progress, finish, release, loss, cancel, artifact records) are single statements on a
    raw connection: the same calls on a store that goes through SQLAlchemy leave the same
    rows, times aside, in every step."""
    raw = SqlJobStore(f"sqlite:///{tmp_path / 'raw.db'}")
    ref = SqlJobStore(f"sqlite:///{tmp_path / 'ref.db'}")
    ref._raw_path = None
    assert raw._raw_path is not None
    times = ("created_at", "updated_at", "started_at", "finished_at", "heartbeat_at")

    def rows(s: SqlJobStore) -> list[dict[str, object]]:
        with s.engine.connect() as c:
            jobs = [{k: (v is None if k in times else v) for k, v in r._mapping.items()}
                    for r in c.execute(sa.select(s.jobs).order_by(s.jobs.c.seq))]
            arts = [dict(r._mapping) for r in c.execute(
                sa.select(s.artifacts).order_by(s.artifacts.c.subject, s.artifacts.c.name))]
        return jobs + arts

    def both(call):  # type: ignore[no-untyped-def]
        a, b = call(raw), call(ref)
        if hasattr(a, "__dict__"):
            a, b = ({k: v for k, v in x.__dict__.items() if k not in times} for x in (a, b))
        assert a == b
        assert rows(raw) == rows(ref)
        return a

    for s in (raw, ref):
        s.create_schema()
        for i in range(4):  # the same ids in both stores
            s.create_job(NewJob(owner="o", part_id="prt_x", request={"i": i},
                                request_hash=f"h{i}", idempotency_key=f"k{i}", id=f"pln_{i}"))
    first = both(lambda s: s.claim_next("host:1/0", 11))
    assert first["id"] == "pln_0" and first["status"] == RUNNING and first["attempts"] == 1
    both(lambda s: s.claim_next("host:1/1", None))
    both(lambda s: s.set_progress("pln_0", 1, 0.4, "planning"))
    assert not both(lambda s: s.set_progress("pln_0", 2, 0.5, "stale attempt"))
    assert both(lambda s: s.finish("pln_0", 1, SUCCEEDED, stats={"n": 3, "t": 0.5}))
    assert not both(lambda s: s.finish("pln_0", 1, FAILED, error="again"))  # final already
    assert both(lambda s: s.release("pln_1", 1, "attempt 1: the server stopped; re-queued"))
    both(lambda s: s.claim_next("host:1/0", 12))  # pln_1 again, attempt 2
    assert both(lambda s: s.lose("pln_1", 2, "killed", 5)) == QUEUED
    assert both(lambda s: s.cancel("pln_3"))["status"] == CANCELED
    for size in (10, 20):  # a second put replaces the record
        rec = ArtifactRecord(subject="pln_0", name="result.json", path="pln_0/result.json",
                             media_type="application/json", size=size, sha256="ab" * 32,
                             created_at=1.5)
        both(lambda s: s.put_artifact(rec))
    both(lambda s: s.get_artifact("pln_0", "result.json"))
    while both(lambda s: s.claim_next("w", None)) is not None:
        pass
    counts = both(lambda s: s.count_by_status())
    assert {k: n for k, n in counts.items() if n} == {SUCCEEDED: 1, RUNNING: 2, CANCELED: 1}
    raw.dispose()
    ref.dispose()


def test_raw_sqlite_writes_wait_for_the_writer_lock(tmp_path: Path) -> None:
    """A raw write (here a worker's finish) polls while another connection holds SQLite's
    writer lock and lands once it is released; try_create_job(wait=) polls up to its wait
    and then answers None."""
    url = f"sqlite:///{tmp_path / 'lock.db'}"
    s = SqlJobStore(url)
    s.create_schema()
    job, _ = s.create_job(new_job("o"))
    assert s.claim_next("w", None) is not None
    other = sqlite3.connect(str(tmp_path / "lock.db"), isolation_level=None,
                            check_same_thread=False)
    other.execute("BEGIN IMMEDIATE")
    t0 = time.monotonic()
    assert s.try_create_job(new_job("o"), wait=0.05) is None
    assert 0.05 <= time.monotonic() - t0 < 1.0
    released = threading.Timer(0.2, other.execute, ("COMMIT",))
    released.start()
    t0 = time.monotonic()
    assert s.finish(job.id, 1, SUCCEEDED)
    assert time.monotonic() - t0 >= 0.15
    released.join()
    done = s.get_job(job.id)
    assert done is not None and done.status == SUCCEEDED
    other.execute("BEGIN IMMEDIATE")
    threading.Timer(0.02, other.execute, ("COMMIT",)).start()
    assert s.try_create_job(new_job("o"), wait=2.0) is not None  # the lock came free in time
    other.close()
    s.dispose()


def test_try_create_job_on_sqlite(tmp_path: Path) -> None:
    """try_create_job stores what create_job would (the same record, the idempotent job, the
    conflict), and answers None at once while another connection holds the writer lock,
    which a store write (_begin) then waits for by polling and gets when it is released."""
    url = f"sqlite:///{tmp_path / 'try.db'}"
    s = SqlJobStore(url)
    s.create_schema()
    done = s.try_create_job(new_job("o", key="k"))
    assert done is not None
    job, created = done
    assert created and job == s.get_job(job.id) and job.status == QUEUED
    twin, made = s.create_job(new_job("o", key="k2"))
    assert made
    own = ("seq", "id", "idempotency_key", "created_at", "updated_at")
    assert {k: v for k, v in job.__dict__.items() if k not in own} == {
        k: v for k, v in twin.__dict__.items() if k not in own}
    again = s.try_create_job(new_job("o", key="k"))
    assert again is not None and again == (job, False)
    with pytest.raises(IdempotencyConflict):
        s.try_create_job(new_job("o", key="k", digest="other"))
    other = sqlite3.connect(str(tmp_path / "try.db"), isolation_level=None,
                            check_same_thread=False)
    other.execute("BEGIN IMMEDIATE")  # another process writing
    assert s.try_create_job(new_job("o")) is None
    released = threading.Timer(0.2, other.execute, ("COMMIT",))
    released.start()
    t0 = time.monotonic()
    late, made = s.create_job(new_job("o"))  # polls for the lock
    assert made and time.monotonic() - t0 >= 0.15
    released.join()
    assert s.try_create_job(new_job("o")) is not None
    other.close()
    s.dispose()

def test_parts_dedup_and_ownership(store: SqlJobStore) -> None:
    rec = part_record("alice")
    assert store.add_part(rec) == (rec, True)
    again, created = store.add_part(rec)
    assert not created and again.id == rec.id and again.bounds == rec.bounds
    assert store.get_part(rec.id, "alice") is not None
    assert store.get_part(rec.id, "bob") is None


def test_job_lifecycle_and_compare_and_set(store: SqlJobStore) -> None:
    job, created = store.create_job(new_job())
    assert created and job.status == QUEUED and job.attempts == 0
    claimed = store.claim_next("w/0", 123)
    assert claimed is not None and claimed.id == job.id
    assert claimed.status == RUNNING and claimed.attempts == 1 and claimed.worker_pid == 123
    assert store.claim_next("w/1", 124) is None  # nothing else queued
    assert store.set_progress(job.id, 1, 0.5, "halfway")
    assert not store.set_progress(job.id, 2, 0.6, "a stale attempt")  # wrong attempt
    got = store.get_job(job.id)
    assert got is not None and (got.fraction, got.stage) == (0.5, "halfway")
    assert store.finish(job.id, 1, SUCCEEDED, stats={"planner": {"total": 1.0}})
    assert not store.finish(job.id, 1, FAILED, error="late")  # already final
    done = store.get_job(job.id)
    assert done is not None and done.status == SUCCEEDED and done.fraction == 1.0
    assert done.stats == {"planner": {"total": 1.0}} and done.finished_at is not None


def test_lost_attempts_retry_then_fail(store: SqlJobStore) -> None:
    job, _ = store.create_job(new_job())
    for attempt in (1, 2):
        c = store.claim_next("w", None)
        assert c is not None and c.attempts == attempt
        new = store.lose(job.id, attempt, "killed by SIGKILL", max_attempts=3)
        assert new == QUEUED
    c = store.claim_next("w", None)
    assert c is not None and c.attempts == 3
    assert store.lose(job.id, 2, "stale", max_attempts=3) is None  # not the current attempt
    assert store.lose(job.id, 3, "killed by SIGKILL", max_attempts=3) == FAILED
    final = store.get_job(job.id)
    assert final is not None and final.status == FAILED and final.error_kind == "worker_lost"
    assert "SIGKILL" in (final.error or "") and len(final.notes) == 3


def test_release_and_recover(store: SqlJobStore) -> None:
    a, _ = store.create_job(new_job())
    b, _ = store.create_job(new_job())
    ca = store.claim_next("w", None)
    assert ca is not None and ca.id == a.id  # oldest first
    assert store.release(a.id, 1, "shutdown")
    back = store.get_job(a.id)
    assert back is not None and back.status == QUEUED and back.lost_attempts == 0
    store.claim_next("w", None)
    store.claim_next("w", None)
    assert store.count_by_status()[RUNNING] == 2
    recovered = dict(store.recover_interrupted(max_attempts=1))
    assert recovered == {a.id: FAILED, b.id: FAILED}  # a limit of 1 lost attempt
    assert store.count_by_status()[RUNNING] == 0


def test_cancel(store: SqlJobStore) -> None:
    q, _ = store.create_job(new_job("o"))
    after = store.cancel(q.id, "o")
    assert after is not None and after.status == CANCELED
    assert store.claim_next("w", None) is None
    assert store.cancel(q.id, "someone else") is None
    r, _ = store.create_job(new_job("o"))
    store.claim_next("w", None)
    assert store.cancel(r.id)
    assert not store.finish(r.id, 1, SUCCEEDED)  # the canceled job stays canceled
    got = store.get_job(r.id)
    assert got is not None and got.status == CANCELED


def test_idempotency_keys(store: SqlJobStore) -> None:
    a, created = store.create_job(new_job("o", key="k1", digest="h1"))
    assert created
    b, created = store.create_job(new_job("o", key="k1", digest="h1"))
    assert not created and b.id == a.id
    with pytest.raises(IdempotencyConflict):
        store.create_job(new_job("o", key="k1", digest="h2"))
    c, created = store.create_job(new_job("other owner", key="k1", digest="h2"))
    assert created and c.id != a.id  # keys are per owner


def test_list_pages_and_filter(store: SqlJobStore) -> None:
    ids = [store.create_job(new_job("o"))[0].id for _ in range(5)]
    store.create_job(new_job("p"))
    store.cancel(ids[1])
    page1 = store.list_jobs("o", limit=2)
    page2 = store.list_jobs("o", before_seq=page1[-1].seq, limit=2)
    page3 = store.list_jobs("o", before_seq=page2[-1].seq, limit=2)
    assert [j.id for j in page1 + page2 + page3] == ids[::-1]
    assert [j.id for j in store.list_jobs("o", [CANCELED])] == [ids[1]]


def test_concurrent_claims_never_share_a_job(store: SqlJobStore) -> None:
    ids = {store.create_job(new_job())[0].id for _ in range(12)}
    got: list[str] = []
    lock = threading.Lock()

    def grab() -> None:
        while (j := store.claim_next("w", None)) is not None:
            with lock:
                got.append(j.id)

    threads = [threading.Thread(target=grab) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(got) == sorted(ids)


def test_artifacts_are_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    s = SqlJobStore(f"sqlite:///{tmp_path / 'a.db'}")
    s.create_schema()
    arts = ArtifactStore(tmp_path, s)
    rec = arts.put("pln_1", "result.json", b'{"ok": 1}', "application/json")
    assert rec.size == 9 and arts.read("pln_1", "result.json") == b'{"ok": 1}'

    def crash(src: str, dst: str) -> None:
        raise OSError("disk gone mid-write")

    monkeypatch.setattr(atomic_files.os, "replace", crash)  # the writer artifacts use
    with pytest.raises(OSError):
        arts.put("pln_1", "result.json", b'{"ok": 2, "partial": true}', "application/json")
    monkeypatch.undo()
    # the old content is intact and no temporary file is left behind
    assert arts.read("pln_1", "result.json") == b'{"ok": 1}'
    assert [p.name for p in (tmp_path / "artifacts" / "pln_1").iterdir()] == ["result.json"]
    # a temporary file left by a hard crash is swept at start-up
    (tmp_path / "artifacts" / "pln_1" / ".tmp-result.json.x").write_bytes(b"half")
    assert arts.sweep_temporary() == 1
    s.dispose()


@pytest.mark.postgres
def test_server_on_postgresql(tmp_path: Path) -> None:
    schema = "visplan_srv_" + uuid.uuid4().hex[:10]
    env = {"VISPLAN_DATABASE_URL": PG_URL.replace("+psycopg", ""),
           "VISPLAN_DATABASE_SCHEMA": schema}
    try:
        # a server of its own: its store is PostgreSQL
        with ServerProcess(tmp_path / "data", workers=1, env=env) as srv, \
                httpx.Client(base_url=srv.url, timeout=60) as http:
            part, target, ws = planner.scenes.figure9()
            r = http.post("/v1/parts?filename=f9.stl&units=mm",
                          content=bytes(part.mesh.export(file_type="stl")))
            assert r.status_code == 201, r.text
            body = {"part_id": r.json()["id"],
                    "target": {"polygon": target.polygon.tolist()},
                    "workspace": {"min": ws.lo.tolist(), "max": ws.hi.tolist()}}
            plan = http.post("/v1/plans", json=body).json()["id"]
            st = wait_final(http, plan, timeout=90)
            assert st["status"] == "succeeded", st
            assert len(http.get(f"/v1/plans/{plan}/result").json()["visible_region"]["components"]) == 2
        assert not (tmp_path / "data" / "visplan.db").exists()  # the store really was PostgreSQL
        engine = sa.create_engine(PG_URL)
        with engine.connect() as c:
            n = c.execute(sa.text(f'SELECT count(*) FROM "{schema}".visplan_jobs')).scalar()
        assert n == 1
    finally:
        drop_pg_schema(schema)


# ------------------------------------------------------------------ delete, retention, quotas
def job_on(store: SqlJobStore, owner: str, part_id: str, occluders: tuple[str, ...] = ()) -> str:
    job, _ = store.create_job(NewJob(owner=owner, part_id=part_id,
                                     request={"part_id": part_id,
                                              "occluder_part_ids": list(occluders)},
                                     request_hash=uuid.uuid4().hex))
    return job.id


def finish_job(store: SqlJobStore, job_id: str, status: str = SUCCEEDED) -> None:
    job = store.claim_next("w", 1)
    assert job is not None and job.id == job_id
    assert store.finish(job_id, job.attempts, status)


def test_delete_part_refused_while_a_live_job_uses_it(store: SqlJobStore) -> None:
    part, occ = part_record("alice"), part_record("alice")
    store.add_part(part)
    store.add_part(occ)
    assert store.delete_part(part.id, "bob") == ("missing", [])
    live = job_on(store, "alice", part.id, occluders=(occ.id,))
    assert store.delete_part(part.id, "alice") == ("in_use", [live])
    assert store.delete_part(occ.id, "alice") == ("in_use", [live])  # as an occluder
    store.put_artifact(ArtifactRecord(
        subject=part.id, name="source", path=f"artifacts/{part.id}/source",
        media_type="model/stl", size=10, sha256="0" * 64, created_at=time.time()))
    finish_job(store, live)
    assert store.delete_part(part.id, "alice") == ("deleted", [])
    assert store.get_part(part.id) is None and store.get_artifact(part.id, "source") is None
    assert store.delete_part(part.id, "alice") == ("missing", [])
    assert store.get_job(live) is not None  # finished plans keep their results


def test_delete_job_only_when_final(store: SqlJobStore) -> None:
    a = job_on(store, "alice", "prt_x")
    assert store.delete_job(a, "alice") == ("in_use", QUEUED)
    assert store.delete_job(a, "bob") == ("missing", None)
    store.claim_next("w", 1)
    assert store.delete_job(a, "alice") == ("in_use", RUNNING)
    assert store.finish(a, 1, FAILED, error="x")
    assert store.delete_job(a, "alice") == ("deleted", None)
    assert store.get_job(a) is None
    assert store.delete_job(a) == ("missing", None)


def test_expired_and_usage(store: SqlJobStore) -> None:
    import dataclasses

    now = time.time()
    long_ago = now - 1000

    def rec(created: float) -> PartRecord:
        return dataclasses.replace(part_record("alice"), created_at=created)

    stale, fresh, reused, busy = rec(long_ago), rec(now), rec(long_ago), rec(long_ago)
    for r in (stale, fresh, reused, busy):
        store.add_part(r)
    done = job_on(store, "alice", reused.id)
    finish_job(store, done)
    live = job_on(store, "alice", busy.id)
    assert store.usage("alice") == {"parts": 4, "bytes": 40, "live_jobs": 1}
    assert store.usage("bob") == {"parts": 0, "bytes": 0, "live_jobs": 0}
    # cutoff between: only the part nobody named since, and no plan (they finished now)
    assert store.expired(now - 500) == ([], [stale.id])
    # cutoff in the future: every final plan, every part no plan named since
    jobs, parts = store.expired(now + 10)
    assert jobs == [done] and set(parts) == {stale.id, fresh.id, reused.id, busy.id}
    assert store.known_subjects([stale.id, done, live, "prt_gone", "pln_gone"]) == {
        stale.id, done, live}


# ------------------------------------------------------------------ the Celery executor's calls
def test_claim_by_id_runs_a_job_once(store: SqlJobStore) -> None:
    job, _ = store.create_job(new_job())
    with ThreadPoolExecutor(8) as pool:
        got = list(pool.map(lambda k: store.claim(job.id, f"host:{k}", k), range(16)))
    winners = [g for g in got if g is not None]
    assert len(winners) == 1 and winners[0].attempts == 1 and winners[0].status == RUNNING
    assert store.claim(job.id, "late", 1) is None  # a re-delivered message is dropped
    assert store.heartbeat(job.id, 1) and not store.heartbeat(job.id, 2)
    assert store.finish(job.id, 1, SUCCEEDED)
    assert store.claim(job.id, "again", 1) is None and not store.heartbeat(job.id, 1)
    assert store.get_job(job.id).attempts == 1  # type: ignore[union-attr]


def test_stale_running_jobs_are_found_by_their_heartbeat(store: SqlJobStore) -> None:
    a, _ = store.create_job(new_job(digest="a"))
    b, _ = store.create_job(new_job(digest="b"))
    store.claim(a.id, "w", 1)
    store.claim(b.id, "w", 2)
    time.sleep(0.05)
    cutoff = time.time()
    assert {j.id for j in store.stale_running(cutoff)} == {a.id, b.id}
    assert store.heartbeat(b.id, 1)
    assert [j.id for j in store.stale_running(cutoff)] == [a.id]
    # a lost job is re-queued undispatched, so that a dispatcher sends it again
    assert store.lose(a.id, 1, "silent", max_attempts=3) == QUEUED
    assert store.get_job(a.id).dispatched_at is None  # type: ignore[union-attr]


def test_each_job_is_dispatched_by_one_caller(store: SqlJobStore) -> None:
    ids = [store.create_job(new_job(digest=str(k)))[0].id for k in range(12)]
    with ThreadPoolExecutor(4) as pool:
        taken = list(pool.map(lambda _: store.take_undispatched(), range(4)))
    flat = [i for t in taken for i in t]
    assert sorted(flat) == sorted(ids)  # every job once, none twice
    assert store.take_undispatched() == []
    store.clear_dispatch(ids[:2])
    assert sorted(store.take_undispatched()) == sorted(ids[:2])
    # sent again after the broker lost them: the oldest first, at most as many as asked
    assert store.redispatch(time.time() - 60, 5) == []  # all were sent just now
    assert store.redispatch(time.time() + 1, 3) == ids[:3]
    assert store.redispatch(time.time() + 1, 0) == []


def test_blobs_go_with_their_subject(store: SqlJobStore, tmp_path: Path) -> None:
    """Artifact bytes in the database: a host with an empty folder reads what another wrote,
    a stale cached copy is replaced, and deleting the job deletes them."""
    job, _ = store.create_job(new_job())
    one = ArtifactStore(tmp_path / "host1", store, in_database=True)
    two = ArtifactStore(tmp_path / "host2", store, in_database=True)
    one.put(job.id, "result.json", b'{"v": 1}', "application/json")
    assert two.read(job.id, "result.json") == b'{"v": 1}'
    assert (tmp_path / "host2" / "artifacts" / job.id / "result.json").read_bytes() == b'{"v": 1}'
    time.sleep(0.01)
    one.put(job.id, "result.json", b'{"v": 2}', "application/json")  # same size, newer
    os.utime(tmp_path / "host2" / "artifacts" / job.id / "result.json", (1.0, 1.0))
    assert two.read(job.id, "result.json") == b'{"v": 2}'
    files_only = ArtifactStore(tmp_path / "host3", store)
    assert files_only.read(job.id, "result.json") is None  # without the database: not here
    store.put_blob(job.id, "a1.x.in", b"piece")
    assert store.blob_names(job.id, "a1.") == ["a1.x.in"]
    assert store.delete_blobs(job.id, "a1.") == 1 and store.blob_names(job.id, "a1.") == []
    store.claim(job.id, "w", 1)
    store.finish(job.id, 1, SUCCEEDED)
    assert store.delete_job(job.id)[0] == "deleted"
    assert store.get_blob(job.id, "result.json") is None
    assert two.read(job.id, "result.json") is None
