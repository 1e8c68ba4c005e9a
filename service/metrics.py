"""Prometheus metrics of the service: jobs by state and queue depth (read from the store at
scrape time, so they are right after a restart), job durations, worker losses, HTTP latency."""

from __future__ import annotations

from typing import Callable, Iterator

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector

from service.store import STATUSES, JobStore

#: an executor's own gauge: (name, help, labels, value)
Gauge = tuple[str, str, dict[str, str], float]

_DURATION_BUCKETS = (0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800, float("inf"))


class _StoreCollector(Collector):
    def __init__(self, store: JobStore, workers: Callable[[], tuple[int, int]],
                 gauges: Callable[[], list[Gauge]] | None = None) -> None:
        self.store = store
        self.workers = workers
        self.gauges = gauges

    def collect(self) -> Iterator[GaugeMetricFamily]:
        try:
            counts = self.store.count_by_status()
        except Exception:  # the store is down: /readyz says so, metrics stay scrapeable
            counts = {}
        jobs = GaugeMetricFamily("visplan_jobs", "Plan jobs in the store, by state.",
                                 labels=["state"])
        for s in STATUSES:
            jobs.add_metric([s], counts.get(s, 0))
        yield jobs
        yield GaugeMetricFamily("visplan_queue_depth", "Jobs waiting for a worker.",
                                value=counts.get("queued", 0))
        alive, busy = self.workers()
        yield GaugeMetricFamily("visplan_workers_alive", "Live worker processes.", value=alive)
        yield GaugeMetricFamily("visplan_workers_busy", "Worker processes running a job.",
                                value=busy)
        if self.gauges is None:
            return
        try:
            extra = self.gauges()
        except Exception:  # the broker is down: /readyz says so
            extra = []
        families: dict[str, GaugeMetricFamily] = {}
        for name, help_text, labels, value in extra:
            fam = families.get(name)
            if fam is None:
                fam = families[name] = GaugeMetricFamily(name, help_text, labels=sorted(labels))
            fam.add_metric([labels[k] for k in sorted(labels)], value)
        yield from families.values()


class Metrics:
    """The metric objects of one service instance, in their own registry."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.job_duration = Histogram(
            "visplan_job_duration_seconds", "Run time of finished job attempts, by final state.",
            ["state"], buckets=_DURATION_BUCKETS, registry=self.registry)
        self.jobs_finished = Counter("visplan_jobs_finished_total",
                                     "Jobs that reached a final state, by state.", ["state"],
                                     registry=self.registry)
        self.workers_lost = Counter(
            "visplan_worker_losses_total",
            "Worker processes that ended while running a job, by reason.", ["reason"],
            registry=self.registry)
        self.task_retries = Counter(
            "visplan_task_retries_total",
            "Jobs handed to the queue again (Celery executor): after a lost worker, or because "
            "the broker lost the message.", ["reason"], registry=self.registry)
        self.http_latency = Histogram(
            "visplan_http_request_duration_seconds", "HTTP request latency by route and method.",
            ["method", "route", "status"],
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
            registry=self.registry)

    def watch_store(self, store: JobStore, workers: Callable[[], tuple[int, int]],
                    gauges: Callable[[], list[Gauge]] | None = None) -> None:
        """Export job counts from ``store``, worker counts from ``workers()`` (alive, busy)
        and the executor's own ``gauges()`` (e.g. the broker's queue depth)."""
        self.registry.register(_StoreCollector(store, workers, gauges))
