"""The workspace: the axis-aligned box of allowed viewpoints."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.errors import WorkspaceError
from planner.part import Part


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned box of allowed viewpoints, part units: ``lo`` (3,) and ``hi`` (3,)."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        try:
            lo = np.asarray(self.lo, dtype=np.float64).reshape(3)
            hi = np.asarray(self.hi, dtype=np.float64).reshape(3)
        except (TypeError, ValueError) as exc:
            raise WorkspaceError(f"workspace corners must be 3 numbers each: {exc}") from exc
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise WorkspaceError("workspace corners must be finite numbers")
        if not np.all(hi > lo):
            raise WorkspaceError(
                f"workspace max {hi.tolist()} must exceed min {lo.tolist()} on every axis"
            )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @classmethod
    def around(cls, part: Part, factor: float = 3.0) -> Workspace:
        """A cube centred on the part's bounding box, ``factor`` times its largest extent."""
        b = part.bounds
        centre = b.mean(axis=0)
        half = 0.5 * factor * float(np.ptp(b, axis=0).max())
        return cls(centre - half, centre + half)

    def moved(self, offset: np.ndarray) -> Workspace:
        """The same box moved by ``offset`` (3,) part units."""
        d = np.asarray(offset, dtype=np.float64).reshape(3)
        return Workspace(self.lo + d, self.hi + d)

    @property
    def diagonal(self) -> float:
        """Length of the box diagonal, part units."""
        return float(np.linalg.norm(self.hi - self.lo))

    @property
    def volume(self) -> float:
        """Box volume, cubic part units."""
        return float(np.prod(self.hi - self.lo))

    def to_dict(self) -> dict[str, list[float]]:
        """``{"min": [...], "max": [...]}``."""
        return {"min": self.lo.tolist(), "max": self.hi.tolist()}
