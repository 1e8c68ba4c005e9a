"""Scale-out (issue 14): a job's heartbeat and dispatch time, and artifact bytes in the
database so that hosts without a shared disk serve every artifact.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15
"""

import sqlalchemy as sa
from alembic import context, op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def _schema() -> str | None:
    """The tables' schema (PostgreSQL), as service.migrations.upgrade passes it."""
    schema: str | None = context.config.attributes.get("schema")
    return schema


def upgrade() -> None:
    schema = _schema()
    with op.batch_alter_table("visplan_jobs", schema=schema) as batch:
        batch.add_column(sa.Column("heartbeat_at", sa.Double))
        batch.add_column(sa.Column("dispatched_at", sa.Double))
    op.create_table(
        "visplan_blobs",
        sa.Column("subject", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(64), primary_key=True),
        sa.Column("data", sa.LargeBinary, nullable=False),
        schema=schema,
    )


def downgrade() -> None:
    schema = _schema()
    op.drop_table("visplan_blobs", schema=schema)
    with op.batch_alter_table("visplan_jobs", schema=schema) as batch:
        batch.drop_column("dispatched_at")
        batch.drop_column("heartbeat_at")
