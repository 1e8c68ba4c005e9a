"""The visplan HTTP API (FastAPI), versioned under ``/v1``.

:func:`create_app` (:mod:`service.api.app`) builds the application around a
:class:`~service.store.JobStore` and an :class:`~service.executor.Executor` (by default SQLite
in the data folder and local worker processes); the executor is started and stopped by the
app's lifespan. The routes are one module per resource in :mod:`service.api.routes`; what they
share (store, artifacts, executor, settings, the caller's owner id, an owned part, a finished
plan) comes from the ``Annotated`` dependencies of :mod:`service.api.deps`.
"""

from service.api.app import create_app
from service.api.common import (API_VERSION, EXTENSIONS, FORMAT_MEDIA, GLB_MEDIA_TYPE,
                                INLINE_POLYGON_VERTICES, MEDIA_TYPES, PartFormat, plan_status)
from service.api.deps import AppState

__all__ = ["API_VERSION", "EXTENSIONS", "FORMAT_MEDIA", "GLB_MEDIA_TYPE",
           "INLINE_POLYGON_VERTICES", "MEDIA_TYPES", "AppState", "PartFormat", "create_app",
           "plan_status"]
