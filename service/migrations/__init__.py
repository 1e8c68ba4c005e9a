"""Alembic migrations of the job store (:mod:`service.store`), shipped inside the package.

:func:`upgrade` brings a database to the newest revision; :meth:`SqlJobStore.create_schema
<service.store.SqlJobStore.create_schema>` calls it at every start, on SQLite and PostgreSQL,
with a :class:`alembic.config.Config` built here (no ``alembic.ini`` needed). A database whose
tables an older visplan made with ``create_all`` (tables, no version table) is stamped with
the initial revision, which creates exactly that schema, and then upgraded: nothing in it is
touched.

A new revision: change :func:`service.store.job_store_metadata`, then write the revision in
``versions/`` (``alembic -c <a config with script_location = service/migrations> revision
--autogenerate`` drafts one); ``tests/service/test_service_migrations.py`` fails until the two agree.
"""

from __future__ import annotations

from pathlib import Path

import sqlalchemy as sa
from alembic import command
from alembic.config import Config

#: The folder of ``env.py`` and ``versions/``.
MIGRATIONS_DIR = Path(__file__).resolve().parent
#: Alembic's version table, named for visplan: the database may be shared with other apps.
VERSION_TABLE = "visplan_alembic_version"
#: The revision that creates the schema ``create_all`` made before migrations existed.
INITIAL_REVISION = "0001"


def alembic_config(connection: sa.Connection, schema: str | None) -> Config:
    """A Config that runs the migrations on ``connection`` (tables in ``schema``)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["connection"] = connection
    cfg.attributes["schema"] = schema
    return cfg


def upgrade(connection: sa.Connection, schema: str | None = None) -> None:
    """Bring the job store's tables on ``connection`` to the newest revision, adopting a
    database made by ``create_all`` (the tables without a version table) first."""
    cfg = alembic_config(connection, schema)
    inspector = sa.inspect(connection)
    if (not inspector.has_table(VERSION_TABLE, schema=schema)
            and inspector.has_table("visplan_jobs", schema=schema)):
        command.stamp(cfg, INITIAL_REVISION)
    command.upgrade(cfg, "head")
