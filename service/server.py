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


def serve(host: str = "127.0.0.1", port: int = 8000, data_dir: str | os.PathLike[str] = "./data",
          workers: int = 2) -> int:
    """Serve the API on ``host:port`` with ``workers`` planning processes, storing jobs and
    artifacts in ``data_dir`` (other settings from the environment, see
    :class:`service.config.Settings`). Blocks until SIGINT/SIGTERM; returns the exit code.

    The executor is started and stopped by the app's lifespan: on a clean stop, running jobs
    return to the queue; after a crash they are re-queued at the next start.
    """
    import uvicorn

    from service.api import create_app

    logging.basicConfig(level=os.environ.get("VISPLAN_LOG_LEVEL", "INFO").upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        stream=sys.stderr)
    try:
        settings = Settings.from_env(data_dir=Path(data_dir), workers=int(workers))
    except ValueError as e:
        print(f"visplan serve: {e}", file=sys.stderr)
        return 2
    app = create_app(settings)
    try:  # before uvicorn starts, so a conflict is one line and no traceback
        app.state.visplan.executor.acquire()
    except RuntimeError as e:  # another server owns the data folder
        print(f"visplan serve: {e}", file=sys.stderr)
        return 1
    config = uvicorn.Config(app, host=host, port=int(port), log_level="warning",
                            access_log=False, lifespan="on", timeout_graceful_shutdown=10)
    server = _server_class()(config)
    log.info("visplan API on http://%s:%d, data in %s, %d worker(s)", host, port,
             settings.data_dir, settings.workers)
    try:
        server.run()
    except RuntimeError as e:  # e.g. another server owns the data folder
        print(f"visplan serve: {e}", file=sys.stderr)
        return 1
    if not server.started:
        return 1
    return 0
