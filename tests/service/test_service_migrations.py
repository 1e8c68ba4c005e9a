"""The job store's schema comes from the Alembic migrations in service/migrations, run at
every start (SqlJobStore.create_schema), on SQLite and PostgreSQL: the migrated schema and the
models (service.store.job_store_metadata) agree, a database an older visplan made with
``create_all`` is adopted without losing a row, and a second start changes nothing.

PostgreSQL is the server at VISPLAN_TEST_POSTGRES (default 127.0.0.1:5432, database
``test``); without it these tests fail, they do not skip. Each test works in a schema of its
own, dropped at the end."""

from __future__ import annotations

import time
import uuid
from pathlib import Path
from typing import Any, Iterator

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory

from service.migrations import INITIAL_REVISION, VERSION_TABLE, alembic_config
from service.store import NewJob, SqlJobStore, job_store_metadata
from tests.service.helpers import PG_URL, part_record


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def fresh(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[SqlJobStore]:
    """A store on an empty database (its tables not created)."""
    if request.param == "sqlite":
        s = SqlJobStore(f"sqlite:///{tmp_path / 'jobs.db'}")
    else:
        s = SqlJobStore(PG_URL, schema="visplan_mig_" + uuid.uuid4().hex[:10])
    try:
        yield s
    finally:
        s.drop_schema()
        s.dispose()


def _diff(store: SqlJobStore) -> list[Any]:
    """What autogenerate would change to make the database match the models."""
    def ours(name: str | None, type_: str, parent: dict[str, str | None]) -> bool:
        if type_ == "schema":
            return name == store.schema
        return not (type_ == "table" and name == VERSION_TABLE)

    with store.engine.connect() as c:
        ctx = MigrationContext.configure(c, opts={
            "compare_type": True, "compare_server_default": True,
            "include_schemas": store.schema is not None, "include_name": ours})
        return list(compare_metadata(ctx, job_store_metadata(store.schema)))


def _revision(store: SqlJobStore) -> list[str]:
    with store.engine.connect() as c:
        table = sa.Table(VERSION_TABLE, sa.MetaData(schema=store.schema), autoload_with=c)
        return [r[0] for r in c.execute(sa.select(table.c.version_num))]


def _head() -> str:
    with sa.create_engine("sqlite://").connect() as c:
        head = ScriptDirectory.from_config(alembic_config(c, None)).get_current_head()
    assert head is not None
    return head


def _shape(store: SqlJobStore) -> dict[str, Any]:
    """Columns (name, type, nullable), keys, unique constraints and indexes of every table,
    as the database reports them."""
    insp = sa.inspect(store.engine)
    out: dict[str, Any] = {}
    for t in sorted(job_store_metadata().tables):
        out[t] = {
            "columns": [(c["name"], str(c["type"]), c["nullable"], c.get("default"))
                        for c in insp.get_columns(t, schema=store.schema)],
            "pk": insp.get_pk_constraint(t, schema=store.schema)["constrained_columns"],
            "unique": sorted((u["name"] or "", tuple(u["column_names"]))
                             for u in insp.get_unique_constraints(t, schema=store.schema)),
            "indexes": sorted((i["name"] or "", tuple(i["column_names"]), bool(i["unique"]))
                              for i in insp.get_indexes(t, schema=store.schema)),
        }
    return out


def _renamed(value: Any, old: str, new: str) -> Any:
    """``value`` with ``old`` replaced by ``new`` in every string inside it."""
    if isinstance(value, str):
        return value.replace(old, new)
    if isinstance(value, dict):
        return {k: _renamed(v, old, new) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_renamed(v, old, new) for v in value)
    return value


def _create_all(store: SqlJobStore) -> None:
    """create_all of today's models (what the migrations must add up to)."""
    with store.engine.begin() as c:
        if store.schema:
            c.execute(sa.text(f'CREATE SCHEMA IF NOT EXISTS "{store.schema}"'))
    store.metadata.create_all(store.engine)


def _old_create_all(store: SqlJobStore) -> None:
    """The schema as visplan made it before migrations (create_all of the models of then,
    which revision 0001 writes out), without a version table."""
    from alembic import command

    with store.engine.begin() as c:
        if store.schema:
            c.execute(sa.text(f'CREATE SCHEMA IF NOT EXISTS "{store.schema}"'))
        command.upgrade(alembic_config(c, store.schema), INITIAL_REVISION)
        sa.Table(VERSION_TABLE, sa.MetaData(schema=store.schema)).drop(c)
    assert not sa.inspect(store.engine).has_table("visplan_blobs", schema=store.schema)


def test_migrated_schema_agrees_with_the_models(fresh: SqlJobStore) -> None:
    fresh.create_schema()
    assert _diff(fresh) == []
    assert _revision(fresh) == [_head()]
    fresh.create_schema()  # a second start: nothing to do, nothing changed
    assert _revision(fresh) == [_head()] and _diff(fresh) == []


def test_the_migrations_make_exactly_the_create_all_schema(fresh: SqlJobStore,
                                                           tmp_path: Path) -> None:
    """Column types, nullability, keys, unique constraints and index names (PostgreSQL and
    SQLite name some of them after the table and schema) as create_all makes them."""
    fresh.create_schema()
    if fresh.is_sqlite:
        old = SqlJobStore(f"sqlite:///{tmp_path / 'old.db'}")
    else:
        old = SqlJobStore(PG_URL, schema="visplan_old_" + uuid.uuid4().hex[:10])
    try:
        _create_all(old)
        migrated, made = _shape(fresh), _shape(old)
        if not fresh.is_sqlite:  # the schema name is part of some index names
            made = _renamed(made, str(old.schema), str(fresh.schema))
        assert migrated == made
    finally:
        old.drop_schema()
        old.dispose()


def test_a_create_all_database_is_adopted_without_data_loss(fresh: SqlJobStore) -> None:
    _old_create_all(fresh)
    part = part_record("alice")
    fresh.add_part(part)
    # the job row as the old visplan wrote it (today's store reads columns it lacks)
    jobs = sa.Table("visplan_jobs", sa.MetaData(schema=fresh.schema), autoload_with=fresh.engine)
    assert "heartbeat_at" not in jobs.c
    now = time.time()
    with fresh.engine.begin() as c:
        c.execute(jobs.insert().values(
            id="pln_old1", owner="alice", part_id=part.id, request='{"part_id": "%s"}' % part.id,
            request_hash="h", idempotency_key="k1", status="queued", stage="queued", fraction=0.0,
            attempts=0, lost_attempts=0, notes="[]", stats="{}", created_at=now, updated_at=now))
    assert not sa.inspect(fresh.engine).has_table(VERSION_TABLE, schema=fresh.schema)

    fresh.create_schema()  # what a server start does
    job = fresh.get_job("pln_old1")
    assert job is not None

    assert _revision(fresh) == [_head()]
    assert _head() != INITIAL_REVISION  # the later revisions ran on top of it
    assert sa.inspect(fresh.engine).has_table("visplan_blobs", schema=fresh.schema)
    assert fresh.get_part(part.id, "alice") == part
    kept = fresh.get_job(job.id, "alice")
    assert kept is not None and kept.request == {"part_id": part.id} and kept.status == "queued"
    assert fresh.find_by_idempotency_key("alice", "k1") == kept
    assert _diff(fresh) == []
    # and it goes on working: new rows, sequence numbers after the old ones
    job2, created = fresh.create_job(NewJob(owner="alice", part_id=part.id,
                                            request={"part_id": part.id}, request_hash="h2"))
    assert created and job2.seq > job.seq


def test_the_diff_sees_a_model_the_migrations_lack(fresh: SqlJobStore,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """The agreement check can fail: a column added to the models without a revision is a
    difference."""
    fresh.create_schema()
    import service.store as store_module

    real = store_module.job_store_metadata

    def with_extra(schema: str | None = None) -> sa.MetaData:
        md = real(schema)
        table = md.tables[f"{schema}.visplan_jobs" if schema else "visplan_jobs"]
        table.append_column(sa.Column("priority", sa.Integer))
        return md

    monkeypatch.setattr(store_module, "job_store_metadata", with_extra)
    monkeypatch.setitem(globals(), "job_store_metadata", with_extra)
    diff = _diff(fresh)
    assert [d[0] for d in diff] == ["add_column"] and diff[0][3].name == "priority"
