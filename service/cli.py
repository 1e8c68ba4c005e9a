"""The ``visplan`` command line.

Subcommands:

- ``visplan faces PART [--tree]``: list the planar faces of a part.
- ``visplan plan PART --target-face N | --target-polygon "x,y,z ..." [--workspace ...]
  --out plan.glb [--json plan.json]``: compute the viewing region.
- ``visplan example figure9 ...``: plan the seed's Figure-9 scene.
- ``plan``/``example`` with ``--camera cam.json [--constraints cons.json] [--roll R]``: also
  choose comfortable and critical viewpoints (``--json`` output gains ``viewpoints``).
- ``visplan cover PART --target-face N ... [--target-polygon "x,y,z ..." ...] [--workspace ...]
  [--camera cam.json] [--constraints cons.json] --json out.json --out cover.glb``: the fewest
  viewpoints that together see every target (``planner.coverage``), and the robot tour that
  visits them (``robot_adapter.tour``; ``--program prog.json`` writes its joint program).
- ``visplan view PLAN.json VIEWPOINT_ID --out view.png``: render the camera image from a
  viewpoint of a plan written with ``--camera ... --json``.
- ``visplan serve``: run the HTTP API with its workers.
- ``visplan experiment --out DIR [--seed N]``: the seed's camera-placement experiment in
  simulation (calibrate, localize, place the camera at views A-D, render, measure); writes
  ``DIR/A.png`` ... ``DIR/D.png`` and ``DIR/report.json``.
- ``visplan robot urdf NAME [--out FILE] [--camera2gripper "16 numbers"] [--no-camera]``:
  write a shipped robot's URDF (visual and collision geometry; the camera on the simulated
  cell's mount unless given or left out); ``visplan robot srdf NAME ...``: its SRDF for MoveIt.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Callable, Sequence

Command = Callable[[argparse.Namespace], int]


def _add_serve(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("serve", help="run the HTTP API and its worker processes")
    # the defaults are the settings' (service.config.Settings, VISPLAN_* variables): a flag
    # given here overrides its variable
    p.add_argument("--host", default=None,
                   help="bind address (env VISPLAN_HOST; default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None,
                   help="TCP port (env VISPLAN_PORT; default 8000)")
    p.add_argument("--data-dir", default=None,
                   help="folder for the job database and artifacts (env VISPLAN_DATA_DIR; "
                        "default ./data)")
    p.add_argument("--workers", type=int, default=None,
                   help="number of planning worker processes (env VISPLAN_WORKERS; default 2)")
    p.add_argument("--executor", choices=("local", "celery"), default=None,
                   help="local: this server's worker processes run the jobs (the default); "
                        "celery: only the API, jobs go to VISPLAN_BROKER_URL for `visplan "
                        "worker` processes (env VISPLAN_EXECUTOR)")

    def run(args: argparse.Namespace) -> int:
        from service.server import serve  # imported late: the planner commands need no web stack

        return serve(host=args.host, port=args.port, data_dir=args.data_dir, workers=args.workers,
                     executor=args.executor)

    p.set_defaults(func=run)


def _add_worker(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("worker", help="run a Celery worker that plans the jobs of `visplan serve "
                                      "--executor celery` servers")
    p.add_argument("--concurrency", type=int, default=None,
                   help="planning processes (env VISPLAN_WORKERS; default 2)")
    p.add_argument("--data-dir", default=None,
                   help="this host's artifact cache (env VISPLAN_DATA_DIR; default ./data)")
    p.add_argument("--queues", default=None,
                   help="comma-separated queues to take work from (default both: "
                        "visplan.jobs,visplan.pieces)")
    p.add_argument("--hostname", default=None,
                   help="the worker's Celery node name (default visplan@<host>.<pid>)")

    def run(args: argparse.Namespace) -> int:
        from service.server import work

        queues = [q.strip() for q in args.queues.split(",") if q.strip()] if args.queues else None
        return work(concurrency=args.concurrency, data_dir=args.data_dir, queues=queues,
                    hostname=args.hostname)

    p.set_defaults(func=run)


def _floats(text: str, n: int | None = None) -> list[float]:
    vals = [float(x) for x in text.replace(",", " ").split()]
    if n is not None and len(vals) != n:
        raise argparse.ArgumentTypeError(f"expected {n} numbers, got {len(vals)}: {text!r}")
    return vals


def _polygon(text: str) -> list[list[float]]:
    """Parse "x,y,z x,y,z ..." into a vertex list."""
    try:
        pts = [[float(c) for c in tok.split(",")] for tok in text.split()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"bad polygon {text!r}: {exc}") from exc
    if any(len(p) != 3 for p in pts):
        raise argparse.ArgumentTypeError(f"each polygon vertex must be x,y,z: {text!r}")
    return pts


def _stderr_progress(quiet: bool) -> Callable[[float, str], None] | None:
    if quiet:
        return None
    last: dict[str, str | None] = {"stage": None}

    tty = sys.stderr.isatty()

    def report(frac: float, stage: str) -> None:
        if tty:  # one line, rewritten in place
            end = "\n" if frac >= 1.0 else ""
            print(f"\r[{frac * 100:5.1f}%] {stage:<20}", end=end, file=sys.stderr, flush=True)
        elif stage != last["stage"]:  # logs: one line per stage
            print(f"[{frac * 100:5.1f}%] {stage}", file=sys.stderr, flush=True)
        last["stage"] = stage

    return report


def _print_faces(part: Any, tree: bool) -> None:
    print(f"# {part.name}: {len(part.mesh.faces)} triangles, {len(part.faces)} planar faces, "
          f"units {part.units or 'unknown'}, watertight {part.watertight}")
    print(f"{'id':>6} {'area':>12} {'loops':>5}  {'normal':<26} centroid")
    for f in part.faces:
        n = " ".join(f"{x:+.3f}" for x in f.normal)
        c = " ".join(f"{x:.4g}" for x in f.centroid)
        print(f"{f.id:>6} {f.area:>12.6g} {len(f.loops):>5}  {n:<26} {c}")
    if tree:
        from planner.trees import part_loop_trees

        print("\n# loop trees (material loops at odd levels, holes at even levels), each loop with")
        print("# its convex tree (hull, then gulfs; depth = loop level + convex level - 1)")
        for _, root in part_loop_trees(part):
            if not root.children and not root.convex.children:
                continue  # a convex face without holes: a one-node tree
            _print_loop(root, "")


def _print_loop(node: Any, indent: str) -> None:
    kind = "material" if node.material else "hole"
    print(f"{indent}face {node.face_id} level {node.level} {kind} loop: "
          f"{len(node.polygon.exterior.coords) - 1} vertices, area {node.polygon.area:.6g}")
    _print_convex(node.convex, indent + "    ")
    for ch in node.children:
        _print_loop(ch, indent + "  ")


def _print_convex(node: Any, indent: str) -> None:
    kind = "material" if node.material else "hole"
    print(f"{indent}convex depth {node.depth} {kind}: hull of {len(node.hull)} vertices")
    for ch in node.children:
        _print_convex(ch, indent + "  ")


def _cmd_faces(args: argparse.Namespace) -> int:
    import planner

    part = planner.load_part(args.part, units=args.units)
    _print_faces(part, args.tree)
    return 0


def _write_outputs(plan: Any, args: argparse.Namespace, extra: dict[str, Any] | None = None,
                   viewpoints: Any = None) -> None:
    import json

    from planner import exchange

    if args.out:
        exchange.write_bytes_atomic(args.out, exchange.plan_to_glb(plan, viewpoints))
    summary = exchange.plan_summary(plan)
    summary.update(extra or {})
    if args.json:
        exchange.write_bytes_atomic(args.json, json.dumps(summary, indent=2).encode())
    vis = summary["regions"]["visible"]
    print(f"viewing region: {len(vis['components'])} component(s), volume {vis['volume']:.6g}; "
          f"occluded volume {summary['regions']['occluded']['volume']:.6g}; "
          f"{plan.stats['timings_s']['total']:.2f} s")
    for c in vis["components"]:
        print(f"  component {c['index']}: volume {c['volume']:.6g}, centroid "
              + " ".join(f"{x:.4g}" for x in c["centroid"]))
    for v in summary.get("viewpoints", []):
        print(f"  viewpoint {v['id']}: position " + " ".join(f"{x:.4g}" for x in v["position"])
              + f", clearance {v['clearance']:.4g}, bounded by {', '.join(v['bounded_by'])}")
    for inf in summary.get("viewpoints_infeasible", []):
        print(f"  no viewpoint: {inf['message']}", file=sys.stderr)
    for w in plan.warnings:
        print(f"warning: {w}", file=sys.stderr)


def _read_json(path: str) -> dict[str, Any]:
    import json

    from planner.errors import VisplanError

    try:
        with open(path, "rb") as fh:
            return json.loads(fh.read())
    except (OSError, ValueError) as exc:
        raise VisplanError(f"cannot read JSON file {path!r}: {exc}", kind="unreadable") from exc


def _viewpoints_extra(plan: Any, args: argparse.Namespace,
                     source: dict[str, Any]) -> tuple[dict[str, Any], list[Any] | None]:
    """With ``--camera``: the viewpoints, and for the JSON summary the viewpoints, the
    camera, constraints and what ``visplan view`` needs to re-render (the part's source and
    the target)."""
    if not getattr(args, "camera", None):
        return {}, None
    from planner.camera import Camera
    from planner.viewpoints import ViewConstraints, plan_viewpoints

    camera = Camera.from_dict(_read_json(args.camera))
    cons = ViewConstraints.from_dict(_read_json(args.constraints)) if args.constraints else ViewConstraints()
    vps = plan_viewpoints(plan, camera=camera, constraints=cons, roll=args.roll, seed=args.seed)
    return {
        "camera": camera.to_dict(),
        "constraints": cons.to_dict(),
        "roll": args.roll,
        "viewpoints": [v.to_dict() for v in vps],
        "viewpoints_infeasible": [i.to_dict() for i in vps.infeasible],
        "source": source,
    }, vps


def _add_viewpoint_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", help="camera JSON (planner.camera.Camera.from_dict): also plan viewpoints")
    p.add_argument("--constraints", help="optical constraints JSON (planner.viewpoints.ViewConstraints)")
    p.add_argument("--roll", type=float, default=0.0, help="camera roll about the optical axis (rad)")
    p.add_argument("--seed", type=int, default=0, help="seed of the viewpoint search")


def _cmd_view(args: argparse.Namespace) -> int:
    import numpy as np

    import planner
    from planner import exchange
    from planner.camera import Camera
    from planner.errors import VisplanError
    from planner.render import Scene, SceneObject, TargetPolygon, measure_seen, render_png

    summary = _read_json(args.plan)
    vp = next((v for v in summary.get("viewpoints", []) if v.get("id") == args.viewpoint), None)
    if vp is None:
        have = [v.get("id") for v in summary.get("viewpoints", [])]
        raise VisplanError(f"no viewpoint {args.viewpoint!r} in {args.plan} (has {have}; "
                           "plan with --camera to get viewpoints)", kind="unknown_viewpoint")
    src = summary.get("source") or {}
    if src.get("scene") == "figure9":
        from planner import scenes

        meshes = [scenes.figure9()[0].mesh]
    elif src.get("part"):
        meshes = [planner.load_part(src["part"], units=src.get("units")).mesh]
        meshes += [planner.load_part(p).mesh for p in src.get("occluders", [])]
    else:
        raise VisplanError(f"{args.plan} does not say which part it was planned on", kind="unreadable")
    camera = Camera.from_dict(_read_json(args.camera)) if args.camera else Camera.from_dict(summary["camera"])
    tgt = summary["target"]
    poly = np.asarray(tgt["polygon"], dtype=np.float64)
    holes = [np.asarray(h, dtype=np.float64) for h in tgt.get("holes", [])]
    T = np.asarray(vp["camera2object"], dtype=np.float64)
    scene = Scene([SceneObject(mesh=m, name=f"mesh{i}") for i, m in enumerate(meshes)],
                  target=TargetPolygon(poly, holes))
    exchange.write_bytes_atomic(args.out, render_png(camera, T, scene))
    seen = measure_seen(camera, T, meshes, poly, holes)
    print(f"{vp['id']}: wrote {args.out} ({camera.width} x {camera.height}); "
          f"seen fraction of the target {seen.fraction:.6f}")
    return 0


#: a plan given ``--time-budget`` runs in a child process, stopped this many seconds past the
#: budget (counted from the child's start, which takes about 1 s) if it is still running
#: then: the plan checks its budget between its operations, but one manifold3d boolean
#: cannot be interrupted (on the counter's whole face one ran 160 s past a 240 s budget)
HARD_WALL_GRACE_S = 5.0


def _plan(part: Any, target: Any, ws: Any, occluders: list[Any], prune_depth: int | None,
          seconds: float | None, memory_bytes: int | None, quiet: bool) -> Any:
    """``planner.plan_visibility`` with the command line's budget and progress on stderr."""
    import planner

    return planner.plan_visibility(part, target, workspace=ws, occluders=occluders, prune_depth=prune_depth,
                                   progress=_stderr_progress(quiet),
                                   budget=planner.Budget(seconds=seconds, memory_bytes=memory_bytes))


def _plan_without_parts(*args: Any) -> Any:
    """:func:`_plan` in a child process: the plan comes back without its part and occluders,
    which the caller has (the counter's part alone pickles to 39 MiB, 4 s there and back)."""
    plan = _plan(*args)
    plan.part, plan.occluders = None, []
    return plan


def run_within(seconds: float, func: Callable[..., Any], *args: Any) -> Any:
    """``func(*args)`` in a child process that is killed ``seconds`` + :data:`HARD_WALL_GRACE_S`
    after it starts: its result, or ``PlanError(kind="too_complex")`` when it is stopped; a
    ``VisplanError`` it raises comes back with its kind and message. The child is forked from
    this process when it has no other thread (the command line), else by a fork server (then
    ``func`` and its arguments must be picklable)."""
    import threading
    from multiprocessing import resource_tracker

    from planner.errors import PlanError, VisplanError
    from planner.pool import main_hidden
    from service.isolation import ChildFailure, Isolator

    limit = seconds + HARD_WALL_GRACE_S
    # multiprocessing's resource tracker (started here, before any child) with its stderr to
    # /dev/null: a child killed at the wall leaves its worker pool's semaphores to the
    # tracker, which removes them and would print a leak warning for each
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            resource_tracker.ensure_running()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    method = "fork" if threading.active_count() == 1 else "forkserver"
    try:
        with main_hidden():  # a fork server's child does not import the caller's script again
            return Isolator(0, limit, concurrency=1, daemon=False, method=method).run(func, *args)
    except ChildFailure as exc:
        if exc.reason == "timeout":
            raise PlanError(f"the plan passed its time budget of {seconds:.4g} s inside one operation that "
                            f"cannot be interrupted and was stopped at {limit:.4g} s; choose a smaller target "
                            "or workspace, a prune depth, or give it more time", kind="too_complex") from None
        if exc.kind is not None:
            raise VisplanError(exc.message, kind=exc.kind) from None
        raise


def _cmd_plan(args: argparse.Namespace) -> int:
    import planner

    part = planner.load_part(args.part, units=args.units)
    if args.target_face is not None:
        target = planner.Target.from_face(part, args.target_face)
    else:
        target = planner.Target.from_polygon(args.target_polygon)
    ws = planner.Workspace(args.workspace[:3], args.workspace[3:]) if args.workspace else None
    occluders = [planner.load_part(p) for p in args.occluder]
    memory = None if args.memory_budget is None else int(args.memory_budget * 2**20)
    planner.Budget(seconds=args.time_budget, memory_bytes=memory)  # a bad budget is refused here
    call = (part, target, ws, occluders, args.prune_depth, args.time_budget, memory, args.quiet)
    if args.time_budget is None:
        plan = _plan(*call)
    else:
        plan = run_within(args.time_budget, _plan_without_parts, *call)
        plan.part, plan.occluders = part, occluders
    source = {"part": os.path.abspath(args.part), "units": args.units,
              "occluders": [os.path.abspath(p) for p in args.occluder],
              "target_face": args.target_face, "target_polygon": args.target_polygon}
    _write_outputs(plan, args, *_viewpoints_extra(plan, args, source))
    return 0


def _cmd_example(args: argparse.Namespace) -> int:
    import planner
    from planner import scenes

    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, workspace=ws, progress=_stderr_progress(args.quiet))
    _write_outputs(plan, args, *_viewpoints_extra(plan, args, {"scene": args.scene}))
    return 0


def _cover_tour(cov: Any, args: argparse.Namespace) -> tuple[dict[str, Any], Any]:
    """The robot tour of a coverage's views: each view solved for the robot (free roll), the
    reachable ones ordered for the least travel time, and their program, by the service's
    robot program (``service.robotics.robot_program`` with ``tour``, as
    ``GET /v1/coverages/{id}/robot-program`` without the collision checks). Returns the
    summary (``order`` as indices into the views) and the program (None when no view is
    reachable)."""
    from service.robotics import robot_program

    views = [{"id": f"view_{k}", "kind": "coverage", "component": None,
              "camera2object": v.camera2object} for k, v in enumerate(cov.views)]
    prog = robot_program(args.robot, views, cov.part.units, None, None,
                         approach_distance=args.approach_distance, dwell=args.dwell, tour=True)
    index = {v["id"]: k for k, v in enumerate(views)}
    unreachable = [{"view": index[v["id"]], "message": v["error"]["message"],
                    "joint": v["error"]["joint"]} for v in prog["views"] if not v["reachable"]]
    out: dict[str, Any] = {k: prog[k] for k in ("robot", "object2world", "camera2gripper",
                                                "metres_per_part_unit", "units_source")}
    out["unreachable"] = unreachable
    if len(unreachable) == len(views):
        out.update(order=[], travel_time_s=0.0, given_order_travel_time_s=0.0, method=None,
                   program_duration_s=0.0)
        return out, None
    tour = prog["tour"]
    out.update(order=[index[i] for i in tour["order"]], travel_time_s=tour["travel_time_s"],
               given_order_travel_time_s=tour["given_order_travel_time_s"],
               method=tour["method"], program_duration_s=prog["duration"])
    return out, prog


def _cmd_cover(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    import planner
    from planner import exchange
    from planner.camera import Camera
    from planner.coverage import coverage_to_glb, plan_coverage
    from planner.errors import VisplanError
    from planner.viewpoints import ViewConstraints

    order = [a for a in (args.target_order or [])]
    if not order:
        raise VisplanError("give at least two targets (--target-face, --target-polygon)", kind="bad_targets")
    part = planner.load_part(args.part, units=args.units)
    targets = [int(v) if kind == "face" else np.asarray(v, dtype=np.float64) for kind, v in order]
    ws = planner.Workspace(args.workspace[:3], args.workspace[3:]) if args.workspace else None
    camera = Camera.from_dict(_read_json(args.camera)) if args.camera else None
    cons = ViewConstraints.from_dict(_read_json(args.constraints)) if args.constraints else None
    cov = plan_coverage(part, targets, workspace=ws, occluders=[planner.load_part(p) for p in args.occluder],
                        camera=camera, constraints=cons, roll=args.roll, seed=args.seed,
                        progress=_stderr_progress(args.quiet))
    summary = cov.summary()
    summary["target_inputs"] = [{"face": v} if kind == "face" else {"polygon": v} for kind, v in order]
    program = None
    if args.robot:
        summary["tour"], program = _cover_tour(cov, args)
    if args.out:
        exchange.write_bytes_atomic(args.out, coverage_to_glb(cov))
    if args.json:
        exchange.write_bytes_atomic(args.json, json.dumps(summary, indent=2).encode())
    if args.program and program is not None:
        exchange.write_bytes_atomic(args.program, json.dumps(program, indent=2).encode())
    print(f"{len(cov.views)} view(s) see {sum(1 for i in range(len(cov.targets)) if not any(u.target == i for u in cov.unseen))}"
          f" of {len(cov.targets)} targets; set cover {cov.status}; {cov.stats['candidates']} candidates, "
          f"{cov.stats['cells']} cells; {cov.stats['timings_s']['total']:.2f} s")
    for k, v in enumerate(cov.views):
        print(f"  view {k}: targets {v.targets}, position " + " ".join(f"{x:.4g}" for x in v.position)
              + f", clearance {v.clearance:.4g}")
    for u in cov.unseen:
        print(f"  unseen: {u.message}", file=sys.stderr)
    tour = summary.get("tour")
    if tour and tour["order"]:
        print(f"  tour: views {tour['order']}, travel {tour['travel_time_s']:.3f} s "
              f"(given order {tour['given_order_travel_time_s']:.3f} s; {tour['method']}), "
              f"program {tour['program_duration_s']:.3f} s")
    for w in tour["unreachable"] if tour else []:
        print(f"  view {w['view']} unreachable for {args.robot}: {w['message']}", file=sys.stderr)
    return 0


class _TargetOrder(argparse.Action):
    """Collects --target-face and --target-polygon in the order given (dest ``target_order``)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        items = list(getattr(namespace, "target_order", None) or [])
        items.append(("face" if option_string == "--target-face" else "polygon", values))
        namespace.target_order = items


def _add_cover(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("cover", help="the fewest viewpoints that see a set of targets, and the robot tour")
    p.add_argument("part", help="mesh file (STL, OBJ, PLY, OFF, GLB, glTF, 3MF, STEP)")
    p.add_argument("--target-face", type=int, action=_TargetOrder, dest="target_order",
                   help="id of a target face (see visplan faces); may repeat")
    p.add_argument("--target-polygon", type=_polygon, action=_TargetOrder, dest="target_order",
                   help='a target polygon, counter-clockwise from the front: "x,y,z x,y,z ..."; may repeat')
    p.add_argument("--workspace", type=lambda s: _floats(s, 6),
                   help="workspace box x0,y0,z0,x1,y1,z1 (default: 3x the part around it)")
    p.add_argument("--occluder", action="append", default=[], help="extra occluder mesh file; may repeat")
    p.add_argument("--units", help="units of the part's coordinates, e.g. mm")
    p.add_argument("--camera", help="camera JSON (planner.camera.Camera.from_dict; default the Javelin)")
    p.add_argument("--constraints", help="optical constraints JSON (planner.viewpoints.ViewConstraints); "
                                         "every target of a view is always inside its image")
    p.add_argument("--roll", type=float, default=0.0, help="camera roll about the optical axis (rad)")
    p.add_argument("--seed", type=int, default=0, help="seed of the viewpoint search")
    p.add_argument("--robot", default="crr", help="robot for the tour (default crr; '' for no tour)")
    p.add_argument("--program", help="write the tour's joint program (JSON) to this path")
    p.add_argument("--approach-distance", type=float, default=0.05, help="approach stand-off (m)")
    p.add_argument("--dwell", type=float, default=0.5, help="time at each view (s)")
    p.add_argument("--out", help="write the part, targets, regions and views as GLB to this path")
    p.add_argument("--json", help="write the coverage (views, status, unseen targets, tour) to this path")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_cover)


def _add_outputs(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", help="write the part, target and regions as GLB to this path")
    p.add_argument("--json", help="write the JSON summary to this path")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _add_planner_commands(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("faces", help="list the planar faces of a part")
    p.add_argument("part", help="mesh file (STL, OBJ, PLY, OFF, GLB, glTF, 3MF, STEP)")
    p.add_argument("--units", help="units of the part's coordinates, e.g. mm")
    p.add_argument("--tree", action="store_true", help="also print each face's loop tree")
    p.set_defaults(func=_cmd_faces)

    p = sub.add_parser("plan", help="compute the viewing region of a target on a part")
    p.add_argument("part", help="mesh file (STL, OBJ, PLY, OFF, GLB, glTF, 3MF, STEP)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--target-face", type=int, help="id of the target face (see visplan faces)")
    g.add_argument("--target-polygon", type=_polygon,
                   help='target polygon, counter-clockwise from the front: "x,y,z x,y,z ..."')
    p.add_argument("--workspace", type=lambda s: _floats(s, 6),
                   help="workspace box x0,y0,z0,x1,y1,z1 (default: 3x the part around it)")
    p.add_argument("--occluder", action="append", default=[],
                   help="extra occluder mesh file (fixtures); may repeat")
    p.add_argument("--prune-depth", type=int, default=None, help="conservative pruning depth")
    p.add_argument("--time-budget", type=float, default=None, metavar="S",
                   help="stop with a too_complex error past this many seconds, at most "
                        f"{HARD_WALL_GRACE_S:g} s later (default: none)")
    p.add_argument("--memory-budget", type=float, default=None, metavar="MIB",
                   help="stop with a too_complex error past this resident memory (default: none)")
    p.add_argument("--units", help="units of the part's coordinates, e.g. mm")
    _add_outputs(p)
    _add_viewpoint_options(p)
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("example", help="plan a built-in scene (figure9: the seed's experiment)")
    p.add_argument("scene", choices=["figure9"])
    _add_outputs(p)
    _add_viewpoint_options(p)
    p.set_defaults(func=_cmd_example)

    p = sub.add_parser("view", help="render the camera image from a viewpoint of a plan")
    p.add_argument("plan", help="plan JSON written by plan/example --camera ... --json")
    p.add_argument("viewpoint", help="viewpoint id, e.g. c0-comfortable")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--camera", help="camera JSON (default: the plan's camera)")
    p.set_defaults(func=_cmd_view)


def _add_experiment(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("experiment", help="run the seed's camera-placement experiment in simulation")
    p.add_argument("--out", required=True, help="folder for A.png ... D.png and report.json")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampling and the simulation (default 0)")

    def run(args: argparse.Namespace) -> int:
        from robot_adapter.experiment import run_experiment  # late: the other commands need no robot stack

        report = run_experiment(args.out, seed=args.seed)
        for v in report["views"]:
            print(f"{v['name']} {v['kind']:<11} {v['hole']:<5} seen {v['seen_fraction']:.6f} "
                  f"placement error {v['position_error']:.3f} mm")
        cal, loc = report["calibration"], report["localization"]
        print(f"calibration error {cal['rotation_error_deg']:.4f} deg {cal['translation_error'] * 1e3:.4f} mm; "
              f"localization error {loc['rotation_error_deg']:.4f} deg {loc['translation_error'] * 1e3:.4f} mm")
        print(f"wrote {os.path.join(args.out, 'report.json')}")
        return 0

    p.set_defaults(func=run)


def _add_robot(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("robot", help="robot files (URDF)")
    rsub = p.add_subparsers(dest="robot_command", required=True)
    u = rsub.add_parser("urdf", help="write a robot's URDF")
    u.add_argument("name", help="robot name (e.g. crr; see GET /v1/robots)")
    u.add_argument("--out", help="URDF file to write (default: standard output)")
    u.add_argument("--camera2gripper", type=lambda t: _floats(t, 16),
                   help="camera mount: 16 numbers row by row, metres (default: the simulated cell's)")
    u.add_argument("--no-camera", action="store_true", help="leave the camera link out")

    u.set_defaults(func=lambda args: _write_robot_file(args, "urdf"))

    sr = rsub.add_parser("srdf", help="write a robot's SRDF (MoveIt groups, end effector, "
                                      "disabled collision pairs), matching the URDF")
    sr.add_argument("name", help="robot name (e.g. crr)")
    sr.add_argument("--out", help="SRDF file to write (default: standard output)")
    sr.add_argument("--camera2gripper", type=lambda t: _floats(t, 16),
                    help="camera mount as for the URDF")
    sr.add_argument("--no-camera", action="store_true", help="the URDF has no camera link")

    sr.set_defaults(func=lambda args: _write_robot_file(args, "srdf"))


def _write_robot_file(args: argparse.Namespace, kind: str) -> int:
    """``visplan robot urdf|srdf``: the robot's ``kind`` file to ``--out`` or standard output."""
    from service import robotics  # late: the other commands need no robot stack

    c2g = None if args.camera2gripper is None else [args.camera2gripper[i:i + 4] for i in range(0, 16, 4)]
    write = robotics.robot_urdf if kind == "urdf" else robotics.robot_srdf
    text = write(args.name, c2g, camera=not args.no_camera)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``visplan`` command, with every subcommand."""
    parser = argparse.ArgumentParser(prog="visplan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_planner_commands(sub)
    _add_cover(sub)
    _add_serve(sub)
    _add_worker(sub)
    _add_experiment(sub)
    _add_robot(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``visplan`` console script; returns the process exit code."""
    args = build_parser().parse_args(argv)
    from planner.errors import VisplanError

    try:
        return int(args.func(args) or 0)
    except VisplanError as exc:
        print(f"visplan: error ({exc.kind}): {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
