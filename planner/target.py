"""Targets: the planar polygon on the part that a camera must see whole."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from planner.errors import TargetError
from planner.part import Part, face_convex_pieces
from planner.polygon import (
    PlaneFrame,
    convex_pieces,
    plane_frame,
    signed_area_2d,
    validate_polygon,
)


@dataclass(frozen=True)
class Target:
    """A planar target polygon.

    Attributes
    ----------
    polygon : (n, 3) float64
        Outer boundary, counter-clockwise seen from the front (the side ``normal`` points to).
    holes : tuple of (k, 3) float64
        Holes in the target (regions that need not be seen).
    normal : (3,) float64
        Outward unit normal; viewpoints must lie in front of it.
    pieces : list of (j, 3) float64
        Convex pieces whose union is the target, each counter-clockwise from the front.
    face_id : int or None
        The part face the target is, when made with :meth:`from_face`.
    """

    polygon: np.ndarray
    holes: tuple[np.ndarray, ...]
    normal: np.ndarray
    pieces: list[np.ndarray]
    face_id: int | None = None
    frame: PlaneFrame = field(repr=False, default=None)  # type: ignore[assignment]

    @property
    def offset(self) -> float:
        """Plane offset: ``normal · x = offset`` on the target."""
        return float(self.normal @ self.polygon[0])

    @property
    def area(self) -> float:
        """Area, square part units."""
        a = abs(signed_area_2d(self.frame.to_2d(self.polygon)))
        return a - sum(abs(signed_area_2d(self.frame.to_2d(h))) for h in self.holes)

    @property
    def centroid(self) -> np.ndarray:
        """(3,) area centroid of the target, part units."""
        tris = self.mesh().triangles
        w = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
        return (tris.mean(axis=1) * w[:, None]).sum(axis=0) / w.sum()

    @property
    def size(self) -> float:
        """Diameter of the target's bounding box, part units."""
        return float(np.linalg.norm(np.ptp(self.polygon, axis=0)))

    @property
    def min_width(self) -> float:
        """Width (part units) of the target's narrowest convex piece: over its edges, the
        smallest of the largest distances of its vertices from the edge's line."""
        return max(min(_convex_width(self.frame.to_2d(piece)) for piece in self.pieces), 1e-300)

    def moved(self, offset: np.ndarray) -> Target:
        """The same target with every point moved by ``offset`` (3,) part units (its convex
        pieces carried over, not split again)."""
        d = np.asarray(offset, dtype=np.float64).reshape(3)
        f = self.frame
        return replace(self, polygon=self.polygon + d, holes=tuple(h + d for h in self.holes),
                       pieces=[p + d for p in self.pieces], frame=PlaneFrame(f.origin + d, f.u, f.v, f.normal))

    @property
    def hull_width(self) -> float:
        """Width (part units) of the convex hull of the target's outline: over the hull's
        edges, the smallest of the largest distances of its vertices from the edge's line."""
        q = self.frame.to_2d(self.polygon)
        try:
            hull = q[ConvexHull(q).vertices]
        except QhullError:
            return 1e-300
        return max(_convex_width(hull), 1e-300)

    def mesh(self) -> trimesh.Trimesh:
        """The target as a triangle mesh (front-facing), for display."""
        verts, faces, base = [], [], 0
        for p in self.pieces:
            k = len(p)
            verts.append(p)
            faces.extend([[base, base + i, base + i + 1] for i in range(1, k - 1)])
            base += k
        return trimesh.Trimesh(np.vstack(verts), np.array(faces, dtype=np.int64), process=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description."""
        return {
            "face_id": self.face_id,
            "polygon": self.polygon.tolist(),
            "holes": [h.tolist() for h in self.holes],
            "normal": self.normal.tolist(),
            "centroid": self.centroid.tolist(),
            "area": self.area,
            "convex_pieces": len(self.pieces),
        }

    @classmethod
    def from_polygon(
        cls, points: np.ndarray | Sequence[Sequence[float]], holes: Sequence[np.ndarray] = (), *,
        rel_tol: float = 1e-6
    ) -> "Target":
        """A target from an explicit polygon (n, 3), counter-clockwise seen from the front,
        with optional holes. Raises :class:`TargetError` for a polygon that is not planar
        within ``rel_tol`` × its size, has fewer than 3 distinct vertices, zero area, or
        self-intersects."""
        frame, outer2d, holes2d = validate_polygon(points, holes, rel_tol=rel_tol)
        pieces = convex_pieces(frame, outer2d, holes2d)
        poly = frame.to_3d(outer2d)
        # snap the vertices onto the fitted plane so every piece is exactly planar
        return cls(
            polygon=poly,
            holes=tuple(frame.to_3d(h) for h in holes2d),
            normal=frame.normal,
            pieces=pieces,
            face_id=None,
            frame=frame,
        )

    @classmethod
    def from_face(cls, part: Part, face_id: int) -> "Target":
        """The planar face ``face_id`` of ``part`` as the target (its holes included)."""
        faces = part.faces
        if not isinstance(face_id, (int, np.integer)) or not 0 <= int(face_id) < len(faces):
            raise TargetError(
                f"face {face_id!r} does not exist: the part has faces 0..{len(faces) - 1}",
                kind="unknown_face",
            )
        face = faces[int(face_id)]
        frame = plane_frame(face.normal, face.centroid)
        # the face's own triangles, merged into convex pieces, are a valid decomposition
        # even when its boundary loops pinch; snapped onto the face's plane
        pieces = [frame.to_3d(frame.to_2d(p)) for p in face_convex_pieces(part, face)]
        return cls(
            polygon=frame.to_3d(frame.to_2d(face.loops[0])),
            holes=tuple(frame.to_3d(frame.to_2d(h)) for h in face.loops[1:]),
            normal=frame.normal,
            pieces=pieces,
            face_id=int(face_id),
            frame=frame,
        )


def _convex_width(q: np.ndarray) -> float:
    """Width (part units) of the convex polygon ``q`` (k, 2), its vertices in order: over its
    edges, the smallest of the largest distances of its vertices from the edge's line."""
    e = np.roll(q, -1, axis=0) - q
    n = np.column_stack([-e[:, 1], e[:, 0]]) / np.maximum(np.linalg.norm(e, axis=1), 1e-300)[:, None]
    return float(np.abs(((q[None, :, :] - q[:, None, :]) * n[:, None, :]).sum(axis=2)).max(axis=1).min())
