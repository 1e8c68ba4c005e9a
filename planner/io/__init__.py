"""The planner's file I/O, one module per direction so that data flows one way:

- :mod:`planner.io.mesh` reads part meshes (below :class:`planner.part.Part`);
- :mod:`planner.io.gltf` writes plans as GLB (above :class:`planner.plan.Plan`);
- :mod:`planner.io.files` writes files atomically (used by both sides' callers).

This package imports none of them, so that reading a mesh does not load the writers.
"""
