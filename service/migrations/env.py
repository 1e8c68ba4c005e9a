"""Alembic's environment for the job store: runs on the connection that
:func:`service.migrations.upgrade` puts in the Config's attributes (online only)."""

from alembic import context

from service.migrations import VERSION_TABLE
from service.store import job_store_metadata

config = context.config
connection = config.attributes.get("connection")
if connection is None:
    raise RuntimeError("the visplan migrations run through service.migrations.upgrade(), "
                       "which passes the database connection")
schema = config.attributes.get("schema")
context.configure(connection=connection, target_metadata=job_store_metadata(schema),
                  version_table=VERSION_TABLE, version_table_schema=schema,
                  include_schemas=False, render_as_batch=connection.dialect.name == "sqlite")
with context.begin_transaction():
    context.run_migrations()
