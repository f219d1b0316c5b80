"""Alembic environment: migrate the connection the service hands over, or the configured URL."""

from __future__ import annotations

from alembic import context

from service.db import Base, make_engine
from service.migrations import migrating
from service.settings import Settings

target_metadata = Base.metadata
connection = context.config.attributes.get("connection")

if connection is not None:
    context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True)
    context.run_migrations()
else:  # the alembic command line: the same transaction as the service's
    with migrating(make_engine(Settings().url)) as conn:
        context.configure(connection=conn, target_metadata=target_metadata, render_as_batch=True)
        context.run_migrations()
