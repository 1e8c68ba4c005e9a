"""Time and memory budgets in place of a region cap (issue 12): a plan past its budget
stops with ``too_complex`` naming the budget and the stage; a plan that needs more convex
regions than the old cap of 4,000 is no longer refused."""

from __future__ import annotations

import os
from typing import Callable

import numpy as np
import pytest

import planner
from planner import scenes
from planner.budget import Budget, resident_bytes


def test_a_plan_past_its_time_budget_stops_with_the_stage_named() -> None:
    part, target, ws = scenes.figure9()
    with pytest.raises(planner.PlanError) as e:
        planner.plan_visibility(part, target, ws, budget=Budget(seconds=1e-9))
    assert e.value.kind == "too_complex"
    assert "time budget" in str(e.value) and "during" in str(e.value)


def test_a_plan_past_its_memory_budget_stops() -> None:
    part, target, ws = scenes.figure9()
    assert resident_bytes() > 10 * 2**20  # this process holds numpy, trimesh, manifold3d
    with pytest.raises(planner.PlanError) as e:
        planner.plan_visibility(part, target, ws, budget=Budget(memory_bytes=2**20))
    assert e.value.kind == "too_complex" and "memory budget" in str(e.value)


def test_a_budget_the_plan_fits_in_changes_nothing() -> None:
    part, target, ws = scenes.figure9()
    free = planner.plan_visibility(part, target, ws)
    held = planner.plan_visibility(part, target, ws, budget=Budget(seconds=600, memory_bytes=64 * 2**30))
    assert held.visible_volume == free.visible_volume
    assert held.stats["convex_regions"] == free.stats["convex_regions"]


@pytest.mark.parametrize("bad", [dict(seconds=0), dict(seconds=-1.0), dict(memory_bytes=0)])
def test_a_budget_must_be_positive(bad: dict) -> None:
    with pytest.raises(planner.PlanError) as e:
        Budget(**bad)
    assert e.value.kind == "bad_budget"


def test_a_budget_lifts_the_region_cap(monkeypatch: pytest.MonkeyPatch) -> None:
    """With a budget no region count refuses a plan (only the front/back-facing retry of an
    unsure silhouette cell keeps the cap); with neither a budget nor ``max_regions`` the
    default cap stands in for a limit. The cap lowered to 5: the Figure-9 plan needs more."""
    from planner import region

    monkeypatch.setattr(region, "DEFAULT_MAX_REGIONS", 5)
    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, ws, decomposition="pieces", budget=Budget(seconds=600))
    assert plan.stats["convex_regions"] > 5
    for kwargs in ({}, {"max_regions": 5, "budget": Budget(seconds=600)}):
        with pytest.raises(planner.PlanError) as e:
            planner.plan_visibility(part, target, ws, decomposition="pieces", **kwargs)
        assert e.value.kind == "too_complex" and "5 convex regions" in str(e.value)


def test_cli_time_budget_exits_2_with_too_complex(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    from service.cli import main

    path = tmp_path / "figure9.stl"
    scenes.figure9_mesh().export(path)
    part, target, _ = scenes.figure9()
    rc = main(["plan", str(path), "--target-face", str(scenes.figure9_target_face(part)),
               "--time-budget", "1e-9", "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "too_complex" in err and "time budget" in err


class _Stop(Exception):
    pass


def _union_nodes_for_checks() -> tuple[list, np.ndarray]:
    """60 random boxes in the unit cube, and one box less 20 others (a difference large
    enough to be joined neighbours first itself): the union's solids, groups and levels."""
    from planner import csg
    from planner.convex import box_halfspaces

    rng = np.random.default_rng(3)
    front = box_halfspaces(np.zeros(3), np.ones(3))

    def box(lo: np.ndarray, size: np.ndarray) -> csg.Node:
        n = csg.convex_node(box_halfspaces(lo, lo + size), front, 1e-9)
        assert n is not None
        return n

    nodes = [box(rng.uniform(0, 0.8, 3), rng.uniform(0.05, 0.2, 3)) for _ in range(60)]
    big = box(np.full(3, 0.1), np.full(3, 0.8))
    holes = [box(rng.uniform(0.1, 0.8, 3), np.full(3, 0.05)) for _ in range(20)]
    nodes.append(csg.Node("diff", parts=[big, *holes], lo=big.lo, hi=big.hi))
    return nodes, np.full(3, 0.5)


def test_the_union_checks_the_budget_between_its_groups_and_inside_a_large_difference() -> None:
    """``union_nodes`` calls ``check()`` before each solid, each group's union and the large
    difference's own groups (so a plan stops within one group of its budget, not after the
    whole union: the service's grace is 2 s), and the checks change nothing: the same
    volume to the last bit; a check that raises stops the union."""
    from planner import booleans, csg

    nodes, centre = _union_nodes_for_checks()
    calls = []
    checked = csg.union_nodes(nodes, centre, check=lambda: calls.append(1)).volume()
    assert checked == csg.union_nodes(nodes, centre).volume() > 0
    groups = sum(len(level) for level in booleans.union_levels(
        np.array([csg.anchor(n, centre) for n in nodes])))
    inner = sum(len(level) for level in booleans.union_levels(
        np.array([csg.anchor(n, 0.5 * (nodes[-1].lo + nodes[-1].hi)) for n in nodes[-1].parts[1:]])))
    # every solid, every group, the last batch; and inside the difference its 20 solids,
    # its groups and its last batch
    assert len(calls) == len(nodes) + groups + 1 + 20 + inner + 1
    for k in (1, len(nodes), len(calls) - 1):
        with pytest.raises(_Stop):
            csg.union_nodes(nodes, centre, check=_stop_at(k))


def test_the_containment_test_checks_the_budget_by_blocks_and_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """``subdivide.contained`` (the first step of a large union) calls ``check()`` before
    each block of sets and every few holders within one, so a plan stops there within
    a block of its budget (the counter's whole face 2825: it ran 80 s past a 40 s budget),
    and the answer with checks is the one without; a check that raises stops it."""
    from planner import subdivide

    rng = np.random.default_rng(5)
    pts, eqs = [], []
    for _ in range(300):  # cubes of random sizes and places, many inside others
        c, h = rng.uniform(-1, 1, 3), rng.uniform(0.01, 0.8)
        pts.append(c + h * np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float))
        eqs.append(np.vstack([np.hstack([np.eye(3), (c + h)[:, None]]), np.hstack([-np.eye(3), -(c - h)[:, None]])]))
    order = sorted(range(300), key=lambda i: -float(np.ptp(pts[i], axis=0).prod()))
    pts, eqs = [pts[i] for i in order], [eqs[i] for i in order]
    monkeypatch.setattr(subdivide, "CONTAIN_BLOCK", 8)
    monkeypatch.setattr(subdivide, "CONTAIN_CHECK", 8)
    calls: list[int] = []
    got = subdivide.contained(pts, eqs, 1e-12, check=lambda: calls.append(1))
    assert np.array_equal(got, subdivide.contained(pts, eqs, 1e-12))
    assert 0 < got.sum() < 299  # some cubes nest, not all
    # one call per block of sets at least, and more for the blocks' holders
    assert len(calls) > -(-299 // 8)
    with pytest.raises(_Stop):
        subdivide.contained(pts, eqs, 1e-12, check=_stop_at(len(calls)))


def _stop_at(k: int) -> Callable[[], None]:
    """A check that raises on its ``k``-th call."""
    n = [0]

    def check() -> None:
        n[0] += 1
        if n[0] == k:
            raise _Stop

    return check


def _descendants() -> dict[int, tuple[int, str]]:
    """This process's live descendants (not zombies): pid -> (parent pid, command line),
    from /proc."""
    parent: dict[int, int] = {}
    state: dict[int, str] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            state[int(d)], parent[int(d)] = fields[0], int(fields[1])
    out: dict[int, tuple[int, str]] = {}
    for pid in parent:
        p = pid
        while p in parent and p != os.getpid() and p > 1:
            p = parent[p]
        if p == os.getpid() and pid != p and state[pid] != "Z":
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    out[pid] = parent[pid], f.read().replace(b"\0", b" ").decode()
            except OSError:
                pass
    return out


def test_cli_budget_stops_what_does_not_check_it() -> None:
    """Under a time budget the command line runs the plan in a child process and kills it
    ``HARD_WALL_GRACE_S`` past the budget: here the child runs ``time.sleep(60)``, a call
    that, like one manifold3d boolean, never looks at the budget. It is stopped with a
    ``too_complex`` error, in time, and leaves no process behind but the fork server that
    starts such children (and multiprocessing's resource tracker)."""
    import time

    from service import cli

    before = set(_descendants())
    t0 = time.monotonic()
    with pytest.raises(planner.PlanError) as e:
        cli.run_within(1.0, time.sleep, 60)
    took = time.monotonic() - t0
    assert e.value.kind == "too_complex" and "time budget of 1 s" in str(e.value)
    assert 1.0 + cli.HARD_WALL_GRACE_S <= took < 1.0 + cli.HARD_WALL_GRACE_S + 10, took
    time.sleep(0.5)
    # the fork server and multiprocessing's resource tracker are our children; the children
    # the fork server forks (the plan's) are our grandchildren
    left = {pid: cmd for pid, (ppid, cmd) in _descendants().items()
            if pid not in before and not (ppid == os.getpid() and "from multiprocessing." in cmd)}
    assert not left, left


def test_cli_plan_under_a_budget_writes_its_outputs(tmp_path) -> None:
    """A plan that fits its budget comes back from the child process whole: the command
    line writes the glTF and the JSON, with the volume the plan has in this process."""
    import json

    from service.cli import main

    path = tmp_path / "figure9.stl"
    scenes.figure9_mesh().export(path)
    part, target, ws = scenes.figure9()
    face = scenes.figure9_target_face(part)
    out, js = tmp_path / "plan.glb", tmp_path / "plan.json"
    ws_arg = ",".join(str(float(x)) for x in [*ws.lo, *ws.hi])
    rc = main(["plan", str(path), "--target-face", str(face), f"--workspace={ws_arg}",
               "--time-budget", "600", "--quiet", "--out", str(out), "--json", str(js)])
    assert rc == 0 and out.stat().st_size > 0
    here = planner.plan_visibility(planner.load_part(path), planner.Target.from_face(planner.load_part(path), face), ws)
    got = json.loads(js.read_text())["regions"]["visible"]["volume"]
    assert abs(got - here.visible_volume) <= 1e-9 * here.visible_volume, (got, here.visible_volume)
