"""Regions as small CSG expressions over convex half-space sets, and their evaluation.

A :class:`Node` is exact: :meth:`Node.holds` tests points on the half-spaces themselves;
:meth:`Node.manifold` turns it into a manifold3d solid (:mod:`planner.booleans`) for the
meshes of a plan.
"""

from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Iterable

import manifold3d
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from planner.booleans import UNION_GROUP, manifold_hull, union, union_local
from planner.convex import polytope_vertices


@dataclass
class Node:
    """A region as a small CSG expression over convex half-space sets.

    ``op`` is ``"convex"`` (``rows`` (q, 4), ``verts`` (k, 3) its polytope's vertices),
    ``"union"`` or ``"inter"`` (intersection) of ``parts``, or ``"diff"``: ``parts[0]`` minus
    the union of ``parts[1:]``.
    ``lo``, ``hi`` (3,) bound the region.
    """

    op: str
    lo: np.ndarray
    hi: np.ndarray
    rows: np.ndarray | None = None
    verts: np.ndarray | None = None
    parts: list[Node] = field(default_factory=list)

    def count(self) -> int:
        """Number of convex leaves."""
        return 1 if self.op == "convex" else sum(p.count() for p in self.parts)

    def manifold(self) -> manifold3d.Manifold:
        """The region as a manifold3d solid."""
        if self.op == "convex":
            assert self.verts is not None  # a convex node always has its vertices
            return manifold_hull(self.verts)
        if self.op == "union":
            return union([p.manifold() for p in self.parts])
        if self.op == "inter":
            return manifold3d.Manifold.batch_boolean([p.manifold() for p in self.parts],
                                                     manifold3d.OpType.Intersect)
        rest = self.parts[1:]
        if len(rest) > 2 * UNION_GROUP:
            return self.parts[0].manifold() - union_nodes(rest, 0.5 * (self.lo + self.hi))
        return self.parts[0].manifold() - union([p.manifold() for p in rest])

    def holds(self, pts: np.ndarray, tol: float, inclusive: bool = True) -> np.ndarray:
        """(n,) bool: points (n, 3) in the region; on its boundary (within ``tol``) they count
        as inside when ``inclusive``, outside otherwise (subtracted parts flip this, so a
        boundary point is always counted occluded)."""
        out = np.zeros(len(pts), dtype=bool)
        near = ((pts >= self.lo - tol) & (pts <= self.hi + tol)).all(axis=1)
        if not near.any():
            return out
        q = pts[near]
        if self.op == "convex":
            assert self.rows is not None  # a convex node always has its half-spaces
            d = (q @ self.rows[:, :3].T - self.rows[:, 3]).max(axis=1)
            res = d <= tol if inclusive else d <= -tol
        elif self.op == "union":
            res = np.zeros(len(q), dtype=bool)
            for p in self.parts:
                res |= p.holds(q, tol, inclusive)
        elif self.op == "inter":
            res = np.ones(len(q), dtype=bool)
            for p in self.parts:
                if res.any():
                    res[res] = p.holds(q[res], tol, inclusive)
        else:
            res = self.parts[0].holds(q, tol, inclusive)
            for p in self.parts[1:]:
                if res.any():
                    res &= ~p.holds(q, tol, not inclusive)
        out[near] = res
        return out

    def to_summary(self) -> dict[str, Any]:
        """Operation counts, for the JSON result."""
        if self.op == "convex":
            assert self.rows is not None
            return {"op": "convex", "planes": int(len(self.rows))}
        return {"op": self.op, "parts": [p.to_summary() for p in self.parts]}


def convex_node(rows: np.ndarray | None, front: np.ndarray, tol: float,
                hint: np.ndarray | None = None) -> Node | None:
    """A convex node from half-spaces (q, 4), clipped to ``front`` (the workspace in front of
    the target); None when the region is empty or flat. ``hint``: a likely interior point."""
    if rows is None:
        return None
    rows = np.vstack([rows, front])
    verts = polytope_vertices(rows, tol, hint)
    if verts is None:
        return None
    # snap vertices onto the workspace box and target plane they lie on, so that regions
    # that share those planes meet them exactly (else the booleans leave paper-thin slivers
    # along the box faces)
    dist = verts @ front[:, :3].T - front[:, 3]
    for k in range(len(front)):
        on = np.abs(dist[:, k]) <= tol
        if on.any():
            verts[on] -= dist[on, k][:, None] * front[k, :3]
    return Node("convex", rows=rows, verts=verts, lo=verts.min(axis=0), hi=verts.max(axis=0))


def union_node(nodes: Iterable[Node | None]) -> Node | None:
    """The union of the non-empty nodes, or None."""
    parts = [n for n in nodes if n is not None]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return Node("union", parts=parts, lo=np.min([p.lo for p in parts], axis=0),
                hi=np.max([p.hi for p in parts], axis=0))


def inter_node(nodes: Iterable[Node | None]) -> Node | None:
    """The intersection of the nodes; None when one of them is empty (None) or their bounds
    do not meet."""
    given = list(nodes)
    parts = [n for n in given if n is not None]
    if not parts or len(parts) < len(given):
        return None
    if len(parts) == 1:
        return parts[0]
    lo = np.max([p.lo for p in parts], axis=0)
    hi = np.min([p.hi for p in parts], axis=0)
    if np.any(lo > hi):
        return None
    return Node("inter", parts=parts, lo=lo, hi=hi)


def diff_node(a: Node | None, subtract: Iterable[Node | None]) -> Node | None:
    """``a`` minus the union of the non-empty ``subtract`` nodes that meet its bounds."""
    if a is None:
        return None
    bs = [b for b in subtract if b is not None and np.all(b.lo <= a.hi) and np.all(b.hi >= a.lo)]
    if not bs:
        return a
    return Node("diff", parts=[a, *bs], lo=a.lo, hi=a.hi)


def union_nodes(nodes: list[Node], centre: np.ndarray, runner: Executor | None = None
                ) -> manifold3d.Manifold:
    """The union of the nodes' solids, neighbours first (:func:`planner.booleans.union_local`,
    its groups on the processes of ``runner`` when given), each anchored at its point nearest
    ``centre`` (3,): where a region leaves its occluder."""
    if len(nodes) <= 2 * UNION_GROUP:
        return union([n.manifold() for n in nodes])
    anchors = np.array([anchor(n, centre) for n in nodes])
    return union_local(nodes, anchors, runner)


def anchor(node: Node, centre: np.ndarray) -> np.ndarray:
    """The vertex (3,) nearest ``centre`` (3,) of the node's first convex leaf."""
    while node.op != "convex":
        node = node.parts[0]
    verts = node.verts
    assert verts is not None
    return np.asarray(verts[np.argmin(np.linalg.norm(verts - centre, axis=1))])


def any_convex(nodes: list[Node], q: np.ndarray, tol: float) -> np.ndarray:
    """(n,) bool: points (n, 3) inside (within ``tol``) any of the convex ``nodes``."""
    lo = np.array([n.lo for n in nodes])
    hi = np.array([n.hi for n in nodes])
    out = np.zeros(len(q), dtype=bool)
    for chunk in np.array_split(np.arange(len(q)), max(1, len(q) // 256)):
        if len(chunk) == 0:
            continue
        pts = q[chunk]
        near = np.asarray(((pts[:, None, :] >= lo[None] - tol) & (pts[:, None, :] <= hi[None] + tol)).all(axis=2))
        cand = np.flatnonzero(near.any(axis=0))
        if len(cand) == 0:
            continue
        sub = [_rows(nodes[c]) for c in cand]
        r = np.vstack(sub)
        s = np.cumsum(np.array([0] + [len(x) for x in sub[:-1]]))
        worst = np.maximum.reduceat(pts @ r[:, :3].T - r[:, 3], s, axis=1)
        out[chunk] = ((worst <= tol) & near[:, cand]).any(axis=1)
    return out


def _rows(node: Node) -> np.ndarray:
    assert node.rows is not None, "a convex node has half-spaces"
    return node.rows


def convex_volume(node: Node | None) -> float:
    """Volume of a convex node (cubic part units; 0 for None or a flat one)."""
    if node is None:
        return 0.0
    try:
        return float(ConvexHull(node.verts).volume)
    except QhullError:
        return 0.0
