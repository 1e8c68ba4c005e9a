"""The ``visplan`` command line.

Subcommands:

- ``visplan faces PART [--tree]``: list the planar faces of a part.
- ``visplan plan PART --target-face N | --target-polygon "x,y,z ..." [--workspace ...]
  --out plan.glb [--json plan.json]``: compute the viewing region.
- ``visplan example figure9 ...``: plan the seed's Figure-9 scene.
- ``visplan serve``: run the HTTP API with its workers.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable, Sequence

Command = Callable[[argparse.Namespace], int]


def _add_serve(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    p = sub.add_parser("serve", help="run the HTTP API and its worker processes")
    p.add_argument("--host", default=os.environ.get("VISPLAN_HOST", "127.0.0.1"),
                   help="bind address (env VISPLAN_HOST; default 127.0.0.1)")
    p.add_argument("--port", type=int, default=int(os.environ.get("VISPLAN_PORT", "8000")),
                   help="TCP port (env VISPLAN_PORT; default 8000)")
    p.add_argument("--data-dir", default=os.environ.get("VISPLAN_DATA_DIR", "./data"),
                   help="folder for the job database and artifacts (env VISPLAN_DATA_DIR)")
    p.add_argument("--workers", type=int, default=int(os.environ.get("VISPLAN_WORKERS", "2")),
                   help="number of planning worker processes (env VISPLAN_WORKERS)")

    def run(args: argparse.Namespace) -> int:
        from service.server import serve  # imported late: the planner commands need no web stack

        return serve(host=args.host, port=args.port, data_dir=args.data_dir, workers=args.workers)

    p.set_defaults(func=run)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``visplan`` command, with every subcommand."""
    parser = argparse.ArgumentParser(prog="visplan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_serve(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``visplan`` console script; returns the process exit code."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
