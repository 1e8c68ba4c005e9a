"""Run the visplan API with its workers: ``visplan serve`` calls :func:`serve`."""

from __future__ import annotations

import gc
import logging
import os
import sys
from pathlib import Path

from service.config import Settings

log = logging.getLogger("visplan.server")


def _server_class() -> type:
    import uvicorn

    from service import events

    class Server(uvicorn.Server):
        """uvicorn's server that also ends open event streams when asked to stop, so a
        SIGTERM does not wait for them (uvicorn waits for running responses)."""

        def handle_exit(self, sig: int, frame: object) -> None:
            events.request_shutdown()
            super().handle_exit(sig, frame)  # type: ignore[arg-type]

    return Server


def _settings(command: str, **given: object) -> Settings | None:
    """The settings from the environment with the command line's ``given`` values (None
    values left out), checked, with logging configured; None after printing one line on
    stderr if they are invalid (``visplan <command>: ...``)."""
    if given.get("data_dir") is not None:
        given["data_dir"] = Path(str(given["data_dir"]))
    try:
        settings = Settings.from_env(None, **{k: v for k, v in given.items() if v is not None})
        settings.check_distributed()
    except ValueError as e:
        print(f"visplan {command}: {e}", file=sys.stderr)
        return None
    settings.configure_logging()
    return settings


def serve(host: str | None = None, port: int | None = None,
          data_dir: str | os.PathLike[str] | None = None, workers: int | None = None,
          executor: str | None = None) -> int:
    """Serve the API on ``host:port`` with ``workers`` planning processes, storing jobs and
    artifacts in ``data_dir``; each left None comes from the settings (VISPLAN_HOST,
    VISPLAN_PORT, VISPLAN_DATA_DIR, VISPLAN_WORKERS), as does everything else (see
    :class:`service.config.Settings`). ``executor`` ``celery`` (VISPLAN_EXECUTOR) runs only
    the API: ``visplan worker`` processes run the jobs (:mod:`service.distributed`). Blocks
    until SIGINT/SIGTERM; returns the exit code.

    The executor is started and stopped by the app's lifespan: on a clean stop, running jobs
    return to the queue; after a crash they are re-queued at the next start.
    """
    import uvicorn

    from service.api import create_app

    settings = _settings("serve", host=host, port=port, workers=workers, executor=executor,
                         data_dir=data_dir)
    if settings is None:
        return 2
    app = create_app(settings)
    try:  # before uvicorn starts, so a conflict is one line and no traceback
        app.state.visplan.executor.acquire()
    except RuntimeError as e:  # another server owns the data folder
        print(f"visplan serve: {e}", file=sys.stderr)
        return 1
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning",
                            access_log=False, lifespan="on", timeout_graceful_shutdown=10)
    server = _server_class()(config)
    if settings.executor == "celery":
        log.info("visplan API on http://%s:%d, jobs to the Celery broker, cache in %s",
                 settings.host, settings.port, settings.data_dir)
    else:
        log.info("visplan API on http://%s:%d, data in %s, %d worker(s)", settings.host,
                 settings.port, settings.data_dir, settings.workers)
    # The objects of the start-up (the planner's and the app's modules, the routes, the
    # models: 150,000) out of the cyclic garbage collector's view: a full collection then
    # scans what requests made, instead of pausing all requests for 35 ms or more (under
    # the submit load such pauses were its p99)
    gc.collect()
    gc.freeze()
    try:
        server.run()
    except RuntimeError as e:  # e.g. another server owns the data folder
        print(f"visplan serve: {e}", file=sys.stderr)
        return 1
    if not server.started:
        return 1
    return 0


def work(concurrency: int | None = None, data_dir: str | os.PathLike[str] | None = None,
         queues: list[str] | None = None, hostname: str | None = None) -> int:
    """Run a Celery worker for visplan jobs (``visplan worker``): ``concurrency`` planning
    processes (default VISPLAN_WORKERS), on the broker and job store of the settings
    (VISPLAN_BROKER_URL, VISPLAN_DATABASE_URL); ``data_dir`` is this host's artifact cache.
    Blocks until SIGTERM (warm shutdown) or SIGINT; returns the exit code."""
    settings = _settings("worker", executor="celery", workers=concurrency, data_dir=data_dir)
    if settings is None:
        return 2
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    from service.distributed import run_worker

    log.info("visplan worker: %d process(es), cache in %s", settings.workers, settings.data_dir)
    try:
        run_worker(settings, concurrency=settings.workers, queues=queues,
                   loglevel=settings.log_level, hostname=hostname)
    except SystemExit as e:
        return int(e.code or 0)
    return 0
