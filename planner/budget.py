"""Time and memory budgets of a plan.

A plan's cost follows the size of its answer, which no count of regions bounds well in
advance (4,000 convex regions can take 3 s or 90 s). So instead of refusing plans past a
region count, a plan is given a :class:`Budget` and checks it at every stage and between
the pieces of a stage (each occluding face's regions, each window, each refinement round):
a plan past its budget stops there with ``PlanError(kind="too_complex")`` naming the budget,
the stage and the figure reached. A single boolean of manifold3d cannot be interrupted, so a
stage may overrun by the time of one such operation.
"""

from __future__ import annotations

import os
import resource
import time
from dataclasses import dataclass

from planner.errors import PlanError


@dataclass(frozen=True)
class Budget:
    """Limits on one plan: ``seconds`` of wall time and ``memory_bytes`` of resident memory
    of the planning process (None: no limit)."""

    seconds: float | None = None
    memory_bytes: int | None = None

    def __post_init__(self) -> None:
        if self.seconds is not None and not self.seconds > 0:
            raise PlanError(f"a time budget must be positive, got {self.seconds!r} s", kind="bad_budget")
        if self.memory_bytes is not None and not self.memory_bytes > 0:
            raise PlanError(f"a memory budget must be positive, got {self.memory_bytes!r} bytes",
                            kind="bad_budget")

    def meter(self) -> Meter:
        """A meter that starts counting the time now."""
        return Meter(self)


def resident_bytes() -> int:
    """The resident memory (bytes) of this process now (from ``/proc/self/statm``; where
    that is missing, the peak so far)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


class Meter:
    """Measures one plan against its :class:`Budget`."""

    def __init__(self, budget: Budget) -> None:
        self.budget = budget
        self.start = time.perf_counter()

    @property
    def elapsed(self) -> float:
        """Seconds since the meter started."""
        return time.perf_counter() - self.start

    def check(self, stage: str) -> None:
        """Raise ``PlanError(kind="too_complex")`` when the plan is past its budget; ``stage``
        says where it was."""
        b = self.budget
        if b.seconds is not None and self.elapsed > b.seconds:
            raise PlanError(
                f"the plan passed its time budget of {b.seconds:.4g} s during {stage} "
                f"({self.elapsed:.1f} s so far); choose a smaller target or workspace, a prune "
                "depth, or give it more time", kind="too_complex")
        if b.memory_bytes is not None:
            rss = resident_bytes()
            if rss > b.memory_bytes:
                raise PlanError(
                    f"the plan passed its memory budget of {b.memory_bytes / 2**20:.0f} MiB during "
                    f"{stage} ({rss / 2**20:.0f} MiB resident); choose a smaller target or "
                    "workspace, a prune depth, or give it more memory", kind="too_complex")
