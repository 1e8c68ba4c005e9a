"""The seed's decomposition trees of an occluding face: the loop tree and the convex trees.

*Loop tree*: a face's loops nested as they lie in its plane: the outer boundary (a material
loop, level 1), its holes (hole loops, level 2), islands standing inside a hole (material,
level 3; coplanar faces of the part nested inside another face's hole), and so on.

*Convex tree* of a loop: its convex hull at the root, the *gulfs* (connected components of
hull − polygon) as children, each decomposed the same way (the seed's four-step procedure).

Depth: a convex node at convex level ``c`` of a loop at loop level ``L`` has depth
``L + c − 1``. Odd depths are material, even depths are holes (a gulf of a material polygon
stands for a hole in its hull, a gulf of a hole for material).

The exact evaluation (``docs/algorithm-notes.md``), per convex target piece ``T``:

- ``O(material loop) = O_split(P) − ∪ V(hole loop)`` with ``P`` the loop's polygon as its
  convex tree keeps it, split into convex pieces (the notes' exact alternative to the
  equivalent hole);
- ``V(hole loop) = V(hull) − ∪ O_split(gulf) − ∪ O(island loop)``.

Pruning at depth ``K`` drops the hole-type nodes deeper than ``K`` (a hole filled, a gulf of a
material polygon filled by its hull), which only enlarges the occluder: the viewing region
stays conservative. Material nodes are never dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from planner.part import Face, Part
from planner.polygon import PlaneFrame, convex_pieces, plane_frame

#: gulfs smaller than this fraction of their hull's area are numerical slivers
SLIVER_AREA = 1e-12


@dataclass
class ConvexNode:
    """A node of a convex tree: the convex hull (k, 2) of a simple polygon, in plane
    coordinates, with the gulfs of that polygon as children."""

    hull: np.ndarray
    polygon: Polygon
    depth: int
    children: list["ConvexNode"] = field(default_factory=list)

    @property
    def material(self) -> bool:
        """True at odd depths (material), False at even depths (holes)."""
        return self.depth % 2 == 1

    def kept_polygon(self, prune_depth: int | None) -> Polygon:
        """The polygon this node stands for after pruning: its hull less the kept gulfs."""
        out = Polygon(self.hull)
        for ch in self.children:
            if _dropped(ch, prune_depth):
                continue
            out = out.difference(ch.kept_polygon(prune_depth))
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {
            "kind": "material" if self.material else "hole",
            "depth": self.depth,
            "vertices": len(self.hull),
            "area": float(Polygon(self.hull).area),
            "children": [c.to_dict() for c in self.children],
        }


@dataclass
class LoopNode:
    """A node of the loop tree: a simple polygon (its outer ring) in plane coordinates,
    its convex tree, and the loops nested inside it."""

    polygon: Polygon
    level: int
    convex: ConvexNode
    children: list["LoopNode"] = field(default_factory=list)
    face_id: int | None = None

    @property
    def material(self) -> bool:
        """True at odd levels (material loops), False at even levels (hole loops)."""
        return self.level % 2 == 1

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {
            "kind": "material" if self.material else "hole",
            "level": self.level,
            "face_id": self.face_id,
            "vertices": len(self.polygon.exterior.coords) - 1,
            "area": float(self.polygon.area),
            "convex_tree": self.convex.to_dict(),
            "children": [c.to_dict() for c in self.children],
        }

    def count(self) -> dict[str, int]:
        """Numbers of loop nodes and convex nodes in this subtree, and its depth."""
        conv = _count_convex(self.convex)
        loops, depth = 1, self.convex.depth + _convex_height(self.convex) - 1
        for ch in self.children:
            c = ch.count()
            loops += c["loops"]
            conv += c["convex_nodes"]
            depth = max(depth, c["depth"])
        return {"loops": loops, "convex_nodes": conv, "depth": depth}


def _count_convex(n: ConvexNode) -> int:
    return 1 + sum(_count_convex(c) for c in n.children)


def _convex_height(n: ConvexNode) -> int:
    return 1 + max((_convex_height(c) for c in n.children), default=0)


def _dropped(node: ConvexNode, prune_depth: int | None) -> bool:
    return prune_depth is not None and not node.material and node.depth > prune_depth


def _largest_polygon(geom: Any) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon):
        return list(geom.geoms)
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]


def convex_tree(polygon: Polygon, depth: int, *, _guard: int = 0) -> ConvexNode:
    """The convex tree of a simple polygon (2-D, plane coordinates) rooted at ``depth``."""
    poly = shapely.make_valid(polygon) if not polygon.is_valid else polygon
    parts = _largest_polygon(poly)
    poly = max(parts, key=lambda p: p.area) if parts else polygon
    hull = poly.convex_hull
    hull_xy = np.asarray(hull.exterior.coords)[:-1]
    node = ConvexNode(hull=hull_xy, polygon=Polygon(poly.exterior), depth=depth)
    if _guard > 32:
        return node
    gulfs = hull.difference(Polygon(poly.exterior))
    for g in _largest_polygon(gulfs):
        if g.area <= SLIVER_AREA * hull.area:
            continue
        node.children.append(convex_tree(Polygon(g.exterior), depth + 1, _guard=_guard + 1))
    return node


def loop_tree(frame: PlaneFrame, loops: list[np.ndarray], face_id: int | None = None,
              level: int = 1) -> LoopNode:
    """The loop tree of one face: ``loops[0]`` the outer boundary, the rest its holes
    (3-D loops, (k, 3) each), rooted at ``level``."""
    outer = Polygon(frame.to_2d(loops[0]))
    root = LoopNode(polygon=outer, level=level, convex=convex_tree(outer, level), face_id=face_id)
    for h in loops[1:]:
        hp = Polygon(frame.to_2d(h))
        root.children.append(LoopNode(polygon=hp, level=level + 1, convex=convex_tree(hp, level + 1),
                                      face_id=face_id))
    return root


def nest_islands(trees: list[LoopNode]) -> list[LoopNode]:
    """Nest loop trees of coplanar faces: a tree whose outer loop lies inside a hole of
    another becomes that hole's child (one level deeper). Returns the top-level trees."""
    trees = sorted(trees, key=lambda t: -t.polygon.area)
    top: list[LoopNode] = []
    for t in trees:
        host = _find_hole(top, t.polygon)
        if host is None:
            top.append(t)
        else:
            _relevel(t, host.level + 1)
            host.children.append(t)
    return top


def _find_hole(trees: list[LoopNode], poly: Polygon) -> LoopNode | None:
    probe = poly.representative_point()
    for t in trees:
        if not t.polygon.contains(probe):
            continue
        for h in t.children:
            if not h.material and h.polygon.contains(probe):
                deeper = _find_hole(h.children, poly)
                return deeper or h
    return None


def _relevel(t: LoopNode, level: int) -> None:
    shift = level - t.level
    t.level = level
    t.convex = convex_tree(t.polygon, level)
    for ch in t.children:
        _relevel(ch, ch.level + shift)


def split_material(frame: PlaneFrame, poly: Polygon) -> list[np.ndarray]:
    """Convex pieces (each (k, 3), counter-clockwise from the front) of a material polygon
    (possibly with interior rings) in plane coordinates."""
    out: list[np.ndarray] = []
    for p in _largest_polygon(shapely.make_valid(poly) if not poly.is_valid else poly):
        if p.area <= 0:
            continue
        p = shapely.geometry.polygon.orient(p, 1.0)
        outer = np.asarray(p.exterior.coords)[:-1]
        holes = [np.asarray(r.coords)[:-1] for r in p.interiors]
        out.extend(convex_pieces(frame, outer, holes))
    return out


def _face_tree(face: Face, frame: PlaneFrame) -> LoopNode | None:
    """The loop tree of one face, or None when its loops do not rebuild its area (pinched)."""
    try:
        tree = loop_tree(frame, face.loops, face.id)
        poly = Polygon(tree.polygon.exterior, [h.polygon.exterior for h in tree.children])
        if not poly.is_valid or abs(poly.area - face.area) > 1e-6 * max(face.area, 1e-300):
            return None
    except (ValueError, shapely.errors.GEOSException):
        return None
    return tree


def plane_key(part: Part, face: Face) -> tuple[Any, ...]:
    """A hashable key shared by the faces of a part that lie in one plane, facing one way."""
    return tuple(np.round(face.normal, 6)) + (round(face.offset / max(part.scale, 1e-300), 7),)


def face_loop_trees(part: Part, faces: list[Face]) -> tuple[list[tuple[PlaneFrame, LoopNode]], list[Face]]:
    """Loop trees of ``faces`` of ``part``: one tree per top-level face, with coplanar faces
    that lie inside another face's hole nested there as islands.

    Returns the trees with the frame of their plane, and the faces whose loops do not
    rebuild their area (pinched boundaries), which get no tree.
    """
    groups: dict[tuple[Any, ...], list[Face]] = {}
    for face in faces:
        groups.setdefault(plane_key(part, face), []).append(face)
    out: list[tuple[PlaneFrame, LoopNode]] = []
    rejected: list[Face] = []
    for group in groups.values():
        frame = plane_frame(group[0].normal, group[0].centroid)
        trees = []
        for face in group:
            tree = _face_tree(face, frame)
            if tree is None:
                rejected.append(face)
            else:
                trees.append(tree)
        out.extend((frame, top) for top in nest_islands(trees))
    return out, rejected


def part_loop_trees(part: Part) -> list[tuple[PlaneFrame, LoopNode]]:
    """The loop trees of every face of a part that has more than one triangle."""
    return face_loop_trees(part, [f for f in part.faces if len(f.triangles) > 1])[0]


def tree_face_ids(t: LoopNode) -> list[int]:
    """Ids of the faces a loop tree was built from, outermost first."""
    ids = [t.face_id] if t.face_id is not None else []
    for ch in t.children:
        ids.extend(i for i in tree_face_ids(ch) if i not in ids)
    return ids
