"""${message}

Revision ID: ${up_revision}
Revises: ${down_revision | comma,n}
Create Date: ${create_date}
"""

from alembic import context, op
import sqlalchemy as sa
${imports if imports else ""}

revision = ${repr(up_revision)}
down_revision = ${repr(down_revision)}
branch_labels = ${repr(branch_labels)}
depends_on = ${repr(depends_on)}


def _schema() -> str | None:
    """The tables' schema (PostgreSQL), as service.migrations.upgrade passes it."""
    schema: str | None = context.config.attributes.get("schema")
    return schema


def upgrade() -> None:
    schema = _schema()  # noqa: F841 - pass it as schema= to every op
    ${upgrades if upgrades else "pass"}


def downgrade() -> None:
    schema = _schema()  # noqa: F841 - pass it as schema= to every op
    ${downgrades if downgrades else "pass"}
