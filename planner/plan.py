"""What a plan is: :class:`Plan` (the regions, their components, the exact point test, the
summary) and :class:`Component`. Made by :func:`planner.region.plan_visibility`; the
viewpoints of a plan are :func:`planner.viewpoints.plan_viewpoints`, above this module.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from planner.csg import Node, any_convex
from planner.part import Part
from planner.target import Target
from planner.winding import winding_number
from planner.workspace import Workspace


@dataclass(frozen=True)
class Component:
    """A connected component of the viewing region.

    ``mesh`` is watertight (part units), ``volume`` in cubic part units, ``centroid`` (3,).
    """

    index: int
    volume: float
    centroid: np.ndarray
    mesh: trimesh.Trimesh

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description."""
        return {
            "index": self.index,
            "volume": self.volume,
            "centroid": self.centroid.tolist(),
            "bounds": np.asarray(self.mesh.bounds).tolist(),
        }


@dataclass
class Plan:
    """The result of :func:`planner.region.plan_visibility`.

    Attributes
    ----------
    visible_region, occluded_region : trimesh.Trimesh
        Watertight meshes in part coordinates (empty meshes when a region is empty).
        The occluded region is clipped to the workspace in front of the target.
    components : list of Component
        The viewing region's connected components, largest first.
    stats : dict
        Counts and timings (seconds) of the stages.
    warnings : list of str
        Notes on the input (e.g. a part that is not watertight).
    origin : (3,) float64
        Where the frame the plan was made in has its origin, part coordinates: the
        workspace's centre for a workspace far from the origin, else zeros
        (``planner.region.plan_visibility``). ``regions``, ``solids`` and ``front``, the
        exact description :meth:`contains` evaluates, are in that frame; everything else is
        in part coordinates.
    """

    part: Part
    target: Target
    workspace: Workspace
    occluders: list[Part]
    visible_region: trimesh.Trimesh
    occluded_region: trimesh.Trimesh
    components: list[Component]
    stats: dict[str, Any]
    warnings: list[str]
    regions: list[Node] = field(repr=False, default_factory=list)
    solids: list[trimesh.Trimesh] = field(repr=False, default_factory=list)
    front: np.ndarray = field(repr=False, default=None)  # type: ignore[arg-type]  # always given by plan_visibility
    tol: float = 0.0
    trees: list[dict[str, Any]] = field(repr=False, default_factory=list)
    prune_depth: int | None = None
    volume_given_up_bound: float = 0.0
    clip: float = 0.0
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def visible_volume(self) -> float:
        """Volume of the viewing region, cubic part units."""
        return float(sum(c.volume for c in self.components))

    @property
    def occluded_volume(self) -> float:
        """Volume of the occluded region, cubic part units."""
        return float(self.occluded_region.volume) if len(self.occluded_region.faces) else 0.0

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: which points (n, 3) lie in the viewing region.

        Evaluated on the exact description of the regions (the CSG of convex half-space
        sets, and a float64 winding number for solids removed whole), never by mesh ray
        tests, so points far from the boundary are always classified right. Within ``tol``
        (1e-9 × the workspace diagonal) of the boundary a point counts as outside: the
        answer errs on the conservative side.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        local = p - self.origin if self.origin.any() else p  # the frame the plan was made in
        inside = (local @ self.front[:, :3].T - self.front[:, 3] <= -self.tol).all(axis=1)
        # occluders are clipped ``clip`` above the target plane, so a wall standing on the
        # target could be seen past from points lower than clip * (1 + D / W) (D: distance
        # to the target, W: its narrowest piece's width); those count as not visible
        height = p @ self.target.normal - self.target.offset
        dist = np.linalg.norm(p - self.target.centroid, axis=1) + self.target.size
        inside &= height > 2.0 * self.clip * (1.0 + dist / self.target.min_width)
        idx = np.flatnonzero(inside)
        if len(idx) == 0:
            return np.asarray(inside)
        q = local[idx]
        live = np.ones(len(q), dtype=bool)
        convex = [r for r in self.regions if r.op == "convex"]
        if convex:
            live &= ~any_convex(convex, q, self.tol)
        for r in self.regions:
            if r.op != "convex" and live.any():
                sub = np.flatnonzero(live)
                live[sub[r.holds(q[sub], self.tol, True)]] = False
        for solid in self.solids:
            if live.any():
                sub = np.flatnonzero(live)
                live[sub[winding_number(solid, q[sub]) > 0.5]] = False
        inside[idx] = live
        return np.asarray(inside)

    def summary(self) -> dict[str, Any]:
        """A JSON-serialisable summary: part, target, workspace, regions, stats, warnings."""
        return {
            "part": {
                "name": self.part.name,
                "sha256": self.part.sha256,
                "units": self.part.units,
                "triangles": int(len(self.part.mesh.faces)),
                "faces": len(self.part.faces),
                "watertight": self.part.watertight,
            },
            "target": self.target.to_dict(),
            "workspace": self.workspace.to_dict(),
            "regions": {
                "visible": {
                    "volume": self.visible_volume,
                    "watertight": bool(self.visible_region.is_watertight) if len(self.visible_region.faces) else True,
                    "components": [c.to_dict() for c in self.components],
                },
                "occluded": {"volume": self.occluded_volume},
            },
            "stats": self.stats,
            "warnings": list(self.warnings),
            "prune_depth": self.prune_depth,
            "volume_given_up_bound": self.volume_given_up_bound,
            "decomposition": {"method": self.stats.get("decomposition"), "trees": self.trees},
        }
