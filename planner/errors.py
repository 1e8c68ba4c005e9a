"""Typed errors raised by the planner.

Every error the planner raises on bad input is a :class:`VisplanError`; its ``kind`` is a
short machine-readable code and its message says what is wrong and what to do about it.
The service maps these to HTTP 413/422 problem responses.
"""

from __future__ import annotations


class VisplanError(ValueError):
    """Base class of the planner's input errors.

    Attributes
    ----------
    kind : str
        Machine-readable code, e.g. ``"too_large"``, ``"non_planar"``.
    """

    kind: str = "invalid"

    def __init__(self, message: str, *, kind: str | None = None) -> None:
        super().__init__(message)
        if kind is not None:
            self.kind = kind


class PartError(VisplanError):
    """A part mesh that cannot be used: empty, unreadable, non-finite, no faces, too large.

    ``kind`` is one of ``"empty"``, ``"unreadable"``, ``"unsupported_format"``,
    ``"non_finite"``, ``"no_faces"``, ``"too_large"``.
    """


class TargetError(VisplanError):
    """A target that cannot be used: unknown face, non-planar, degenerate, self-intersecting,
    or facing into the part's material (raised by the plan, which reads the part).

    ``kind`` is one of ``"unknown_face"``, ``"too_few_vertices"``, ``"non_planar"``,
    ``"zero_area"``, ``"self_intersecting"``, ``"bad_hole"``, ``"bad_shape"``,
    ``"faces_into_part"``.
    """


class WorkspaceError(VisplanError):
    """A workspace box that cannot be used (non-finite, empty, inverted, or missing the target)."""


class PlanError(VisplanError):
    """A plan that cannot be computed within the configured limits (``kind="too_complex"``)."""
