"""The job store as it was before migrations (``create_all`` of visplan 0.1): parts, jobs,
artifacts.

Revision ID: 0001
Revises:
Create Date: 2026-12-15
"""

import sqlalchemy as sa
from alembic import context, op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def _schema() -> str | None:
    """The tables' schema (PostgreSQL), as service.migrations.upgrade passes it."""
    schema: str | None = context.config.attributes.get("schema")
    return schema


def upgrade() -> None:
    schema = _schema()
    # written out, not imported from service.store: a revision stays what it was when the
    # models move on. Column(index=True) and Column(unique=True) are kept as create_all had
    # them, so the index and constraint names are the ones existing databases have.
    op.create_table(
        "visplan_parts",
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
        schema=schema,
    )
    op.create_table(
        "visplan_jobs",
        sa.Column("seq", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("id", sa.String(32), nullable=False, unique=True),
        sa.Column("owner", sa.String(64), nullable=False),
        sa.Column("part_id", sa.String(64), nullable=False),
        sa.Column("request", sa.Text, nullable=False),
        sa.Column("request_hash", sa.String(64), nullable=False),
        sa.Column("idempotency_key", sa.String(255)),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("stage", sa.String(64), nullable=False),
        sa.Column("fraction", sa.Double, nullable=False),
        sa.Column("attempts", sa.Integer, nullable=False),
        sa.Column("lost_attempts", sa.Integer, nullable=False),
        sa.Column("worker", sa.String(128)),
        sa.Column("worker_pid", sa.Integer),
        sa.Column("error_kind", sa.String(64)),
        sa.Column("error", sa.Text),
        sa.Column("notes", sa.Text, nullable=False),
        sa.Column("stats", sa.Text, nullable=False),
        sa.Column("created_at", sa.Double, nullable=False),
        sa.Column("started_at", sa.Double),
        sa.Column("finished_at", sa.Double),
        sa.Column("updated_at", sa.Double, nullable=False),
        sa.UniqueConstraint("owner", "idempotency_key", name="uq_visplan_jobs_idem"),
        sa.Index("ix_visplan_jobs_status_seq", "status", "seq"),
        sa.Index("ix_visplan_jobs_owner_seq", "owner", "seq"),
        schema=schema,
    )
    op.create_table(
        "visplan_artifacts",
        sa.Column("subject", sa.String(64), primary_key=True),
        sa.Column("name", sa.String(64), primary_key=True),
        sa.Column("path", sa.Text, nullable=False),
        sa.Column("media_type", sa.String(128), nullable=False),
        sa.Column("size", sa.BigInteger, nullable=False),
        sa.Column("sha256", sa.String(64), nullable=False),
        sa.Column("created_at", sa.Double, nullable=False),
        schema=schema,
    )


def downgrade() -> None:
    schema = _schema()
    op.drop_table("visplan_artifacts", schema=schema)
    op.drop_table("visplan_jobs", schema=schema)
    op.drop_table("visplan_parts", schema=schema)
