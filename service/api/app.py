"""The application factory: :func:`create_app` wires settings, store, executor and the routers."""

import logging
from contextlib import asynccontextmanager
from typing import AsyncIterator

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool

from service.api.common import API_VERSION
from service.api.deps import AppState
from service.api.fastpath import FastPath
from service.api.middleware import BodyLimit, HttpMetrics
from service.api.openapi import install_openapi
from service.api.routes import coverages, events, operations, parts, plans, robots, viewpoints
from service.artifacts import ArtifactStore
from service.config import Settings
from service.docs import install_docs
from service.executor import Executor, LocalProcessExecutor
from service.isolation import ChildFailure, Isolator
from service.metrics import Metrics
from service.problems import install
from service.retention import Retention
from service.store import JobStore, SqlJobStore
from service.viewer import install_viewer

log = logging.getLogger("visplan.api")


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    """Start the executor and the retention sweeps; stop them (and the store) at the end."""
    state: AppState = app.state.visplan
    settings, store, executor = state.settings, state.store, state.executor
    # the data folder's lock first: a second server must not clean up a live one's files
    await run_in_threadpool(executor.acquire)
    await run_in_threadpool(store.create_schema)
    # the data folder is this server's alone with the local executor (it holds the lock); a
    # Celery host's folder is a cache that a worker on the same host may be writing into
    removed = state.artifacts.sweep_temporary(
        0.0 if settings.executor == "local" else max(3600.0, 2 * settings.parse_timeout))
    if removed:
        log.warning("removed %d partial artifact file(s) left by a crash", removed)
    await run_in_threadpool(executor.start)
    try:
        await run_in_threadpool(state.isolator.warm)
    except ChildFailure as e:  # uploads will report it; the rest of the API works
        log.error("the parsing process does not start: %s", e)
    # orphan folders younger than this may be uploads still being parsed
    retention = Retention(store, state.artifacts, settings.retention_days,
                          settings.retention_sweep_seconds,
                          orphan_age=max(3600.0, 2 * settings.parse_timeout))
    retention.start()
    try:
        yield
    finally:
        await run_in_threadpool(retention.stop)
        await run_in_threadpool(executor.stop)
        store.dispose()


def create_app(settings: Settings | None = None, *, store: JobStore | None = None,
               executor: Executor | None = None) -> FastAPI:
    """Build the visplan API.

    Parameters
    ----------
    settings : Settings, optional
        Default: :meth:`Settings.from_env`.
    store : JobStore, optional
        Default: :class:`SqlJobStore` on ``settings.database_url``.
    executor : Executor, optional
        Default: :class:`LocalProcessExecutor` with ``settings.workers`` workers, or
        :class:`service.distributed.CeleryExecutor` when ``settings.executor`` is celery.
    """
    settings = (settings or Settings.from_env()).resolved()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    store = store or SqlJobStore(settings.database_url, settings.database_schema)
    metrics = Metrics()
    if executor is None and settings.executor == "celery":
        from service.distributed import CeleryExecutor  # Celery is needed only then

        executor = CeleryExecutor(store, settings, metrics)
    executor = executor or LocalProcessExecutor(store, settings, metrics)
    metrics.watch_store(store, executor.worker_counts, executor.gauges)
    # every mesh read on behalf of a request happens in a child process (service.isolation)
    isolator = Isolator(settings.parse_memory_mb * 1024 * 1024, settings.parse_timeout,
                        settings.parse_concurrency)
    app = FastAPI(
        title="visplan",
        version=API_VERSION,
        description="Exact occlusion-free camera viewing regions of CAD parts. Upload a part, "
                    "submit a plan job for a target face or polygon, poll it, download the "
                    "regions as JSON or glTF; or submit a coverage job for a set of targets "
                    "(the fewest views that see them all, and the robot tour). Every error is application/problem+json.",
        lifespan=lifespan,
        generate_unique_id_function=lambda route: route.name,
        docs_url=None, redoc_url=None,  # served from the package by install_docs (issue 18)
    )
    install_docs(app)
    install_viewer(app)  # /viewer/ (issue 15)
    app.state.visplan = AppState(settings=settings, store=store,
                                 artifacts=ArtifactStore(
                                     settings.data_dir, store,
                                     in_database=settings.artifact_store == "database"),
                                 executor=executor, metrics=metrics, isolator=isolator)
    install(app)
    # innermost, so the body limit and the HTTP metrics see the fast path's requests too
    app.add_middleware(FastPath)
    app.add_middleware(BodyLimit, upload_limit=settings.max_upload_bytes)
    app.add_middleware(HttpMetrics, metrics=metrics)
    for module in (parts, plans, coverages, viewpoints, robots, events, operations):
        app.include_router(module.router)
    install_openapi(app, settings)
    return app
