"""Retention: the server deletes plans and parts older than ``VISPLAN_RETENTION_DAYS``.

:class:`Retention` runs in a thread of the server that holds the data folder's lock, every
``VISPLAN_RETENTION_SWEEP_SECONDS``: it deletes final plans that finished before the cutoff,
then parts created before it that no plan created since names and no queued or running plan
uses (records first, then files), and, retention or not, artifact folders that belong to no
stored part or plan (left by a crash) once they are older than ``orphan_age`` seconds.
"""

from __future__ import annotations

import logging
import threading
import time

from service.artifacts import ArtifactStore
from service.store import JobStore

log = logging.getLogger("visplan.retention")


class Retention:
    """Deletes what is past retention (see the module docstring).

    Parameters
    ----------
    store, artifacts
        The job store and artifact files of the server.
    days : float
        Keep plans and parts this many days; 0 keeps them forever.
    interval : float
        Seconds between sweeps.
    orphan_age : float
        Age (s) past which a folder of no stored part or plan is removed.
    """

    def __init__(self, store: JobStore, artifacts: ArtifactStore, days: float,
                 interval: float, orphan_age: float) -> None:
        self.store, self.artifacts = store, artifacts
        self.days, self.interval, self.orphan_age = days, interval, orphan_age
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sweep(self, now: float | None = None) -> dict[str, int]:
        """One sweep; returns how many plans, parts and orphan folders it removed."""
        now = time.time() if now is None else now
        out = {"plans": 0, "parts": 0, "orphans": 0}
        if self.days > 0:
            cutoff = now - self.days * 86400.0
            while True:
                jobs, parts = self.store.expired(cutoff)
                removed = 0
                for job_id in jobs:
                    if self.store.delete_job(job_id)[0] == "deleted":
                        self.artifacts.remove_subject(job_id)
                        out["plans"] += 1
                        removed += 1
                for part_id in parts:
                    if self.store.delete_part(part_id)[0] == "deleted":
                        self.artifacts.remove_subject(part_id)
                        out["parts"] += 1
                        removed += 1
                if removed == 0 or (len(jobs) < 500 and len(parts) < 500):
                    break
        out["orphans"] = self.artifacts.sweep_orphans(self.orphan_age)
        if any(out.values()):
            log.info("retention removed %(plans)d plan(s), %(parts)d part(s), "
                     "%(orphans)d orphan folder(s)", out)
        return out

    def start(self) -> None:
        """Sweep now and then every ``interval`` seconds, in a daemon thread."""
        self._thread = threading.Thread(target=self._run, name="visplan-retention", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread (waits for a sweep in progress)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.sweep()
            except Exception:
                log.exception("retention sweep failed; retrying in %g s", self.interval)
            self._stop.wait(self.interval)
