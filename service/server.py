"""Run the visplan API with its workers: ``visplan serve`` calls :func:`serve`."""

from __future__ import annotations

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


def serve(host: str | None = None, port: int | None = None,
          data_dir: str | os.PathLike[str] | None = None, workers: int | None = None) -> int:
    """Serve the API on ``host:port`` with ``workers`` planning processes, storing jobs and
    artifacts in ``data_dir``; each left None comes from the settings (VISPLAN_HOST,
    VISPLAN_PORT, VISPLAN_DATA_DIR, VISPLAN_WORKERS), as does everything else (see
    :class:`service.config.Settings`). Blocks until SIGINT/SIGTERM; returns the exit code.

    The executor is started and stopped by the app's lifespan: on a clean stop, running jobs
    return to the queue; after a crash they are re-queued at the next start.
    """
    import uvicorn

    from service.api import create_app

    given: dict[str, object] = {"host": host, "port": port, "workers": workers,
                                "data_dir": None if data_dir is None else Path(data_dir)}
    try:
        settings = Settings.from_env(None, **{k: v for k, v in given.items() if v is not None})
    except ValueError as e:
        print(f"visplan serve: {e}", file=sys.stderr)
        return 2
    settings.configure_logging()
    app = create_app(settings)
    try:  # before uvicorn starts, so a conflict is one line and no traceback
        app.state.visplan.executor.acquire()
    except RuntimeError as e:  # another server owns the data folder
        print(f"visplan serve: {e}", file=sys.stderr)
        return 1
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning",
                            access_log=False, lifespan="on", timeout_graceful_shutdown=10)
    server = _server_class()(config)
    log.info("visplan API on http://%s:%d, data in %s, %d worker(s)", settings.host,
             settings.port, settings.data_dir, settings.workers)
    try:
        server.run()
    except RuntimeError as e:  # e.g. another server owns the data folder
        print(f"visplan serve: {e}", file=sys.stderr)
        return 1
    if not server.started:
        return 1
    return 0
