"""Python client of the visplan API: :class:`Client` (sync) and :class:`AsyncClient`.

Both wrap httpx; pass ``transport=`` (e.g. ``httpx.MockTransport`` or an ASGI transport) to
talk to something other than a real server::

    from service.client import Client
    with Client("http://127.0.0.1:8000", api_key=None) as c:
        part = c.upload_part("bracket.stl", units="mm")
        plan = c.submit(part.id, face_id=3)
        done = c.wait(plan.id, progress=lambda f, stage: print(f"{f:4.0%} {stage}"))
        glb = c.regions_glb(plan.id, "plan.glb")
        cov = c.submit_coverage(part.id, [{"face_id": 3}, {"face_id": 7}])
        done = c.wait_coverage(cov.id)
        views = c.coverage_result(cov.id).views
        program = c.coverage_robot_program(cov.id)
"""

from __future__ import annotations

import asyncio
import numbers
import os
import time
import uuid
from pathlib import Path
from typing import Any, AsyncIterator, BinaryIO, Callable, Iterator, Mapping, Sequence, TypeVar

import httpx

from service.models import (CoveragePage, CoverageResult, CoverageStatus, FaceInfo, FacePage,
                            PartInfo, PlanPage, PlanResult, PlanStatus)

#: ``progress(fraction, stage)`` callback of :meth:`Client.wait`.
ProgressCallback = Callable[[float, str], None]
FINAL = frozenset({"succeeded", "failed", "canceled"})
Source = str | os.PathLike[str] | bytes | BinaryIO


class ApiError(Exception):
    """An error response of the API; ``problem`` is its RFC 9457 body."""

    def __init__(self, status: int, problem: Mapping[str, Any]) -> None:
        self.status = status
        self.problem = dict(problem)
        super().__init__(f"{status} {problem.get('title', '')}: {problem.get('detail', '')}")

    @property
    def kind(self) -> str | None:
        """The problem's machine-readable ``kind`` (e.g. ``unknown_face``), if any."""
        return self.problem.get("kind")


class PlanFailed(Exception):
    """:meth:`Client.wait` (or :meth:`Client.wait_coverage`) saw the job end ``failed`` or
    ``canceled``; ``status`` is its last status."""

    def __init__(self, status: PlanStatus | CoverageStatus) -> None:
        self.status = status
        why = f": {status.error.kind}: {status.error.message}" if status.error else ""
        noun = "coverage" if isinstance(status, CoverageStatus) else "plan"
        super().__init__(f"{noun} {status.id} {status.status.value}{why}")


def _list_params(status: str | Sequence[str] | None, page_size: int,
                 cursor: str | None) -> list[tuple[str, Any]]:
    """The query of one page of a listing: its size, the states wanted, the cursor."""
    states = [status] if isinstance(status, str) else list(status or [])
    params: list[tuple[str, Any]] = [("limit", page_size)] + [("status", st) for st in states]
    if cursor:
        params.append(("cursor", cursor))
    return params


def _check(r: httpx.Response) -> httpx.Response:
    if r.status_code >= 400:
        try:
            body = r.json()
            if not isinstance(body, dict):
                raise ValueError
        except ValueError:
            body = {"title": r.reason_phrase, "detail": r.text[:500], "status": r.status_code}
        raise ApiError(r.status_code, body)
    return r


def _upload_request(source: Source, filename: str | None, units: str | None,
                    format: str | None) -> dict[str, Any]:
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        data = path.read_bytes()
        filename = filename or path.name
    elif isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    else:
        data = source.read()
        filename = filename or os.path.basename(getattr(source, "name", "") or "") or None
    params = {k: v for k, v in (("filename", filename), ("units", units), ("format", format)) if v}
    return {"content": data, "params": params,
            "headers": {"Content-Type": "application/octet-stream"}}


def _plan_body(part_id: str, face_id: int | None, polygon: Sequence[Sequence[float]] | None,
               holes: Sequence[Sequence[Sequence[float]]], workspace: Any,
               prune_depth: int | None, occluder_part_ids: Sequence[str],
               view: Mapping[str, Any] | None = None) -> dict[str, Any]:
    if (face_id is None) == (polygon is None):
        raise ValueError("give exactly one of face_id and polygon")
    target: dict[str, Any] = ({"face_id": int(face_id)} if face_id is not None else
                              {"polygon": [list(map(float, p)) for p in polygon],  # type: ignore[union-attr]
                               "holes": [[list(map(float, p)) for p in h] for h in holes]})
    body: dict[str, Any] = {"part_id": part_id, "target": target, "prune_depth": prune_depth,
                            "occluder_part_ids": list(occluder_part_ids)}
    if workspace is not None:
        if isinstance(workspace, Mapping):
            body["workspace"] = {"min": list(map(float, workspace["min"])),
                                 "max": list(map(float, workspace["max"]))}
        else:  # (lo, hi) or a planner.Workspace
            lo, hi = (workspace.lo, workspace.hi) if hasattr(workspace, "lo") else workspace
            body["workspace"] = {"min": [float(x) for x in lo], "max": [float(x) for x in hi]}
    for key, value in (view or {}).items():  # camera, constraints, roll, viewpoints
        if value is not None:
            body[key] = value.to_dict() if hasattr(value, "to_dict") else value
    return body


def _target(spec: Any) -> dict[str, Any]:
    """A request target from a face id (int), a ``{"face_id"}`` / ``{"polygon", "holes"}``
    mapping, or a polygon ((n, 3) points, counter-clockwise from the front)."""
    if isinstance(spec, Mapping):
        if "face_id" in spec:
            return {"face_id": int(spec["face_id"])}
        return {"polygon": [list(map(float, p)) for p in spec["polygon"]],
                "holes": [[list(map(float, p)) for p in h] for h in spec.get("holes") or ()]}
    if isinstance(spec, numbers.Integral) and not isinstance(spec, bool):
        return {"face_id": int(spec)}
    return {"polygon": [list(map(float, p)) for p in spec], "holes": []}


def _coverage_body(part_id: str, targets: Sequence[Any], workspace: Any,
                   occluder_part_ids: Sequence[str], camera: Any,
                   constraints: Mapping[str, Any] | None, roll: float | None,
                   seed: int) -> dict[str, Any]:
    """The body of POST /v1/coverages (targets in the order given: result indices are into
    it)."""
    body = _plan_body(part_id, 0, None, (), workspace, None, occluder_part_ids,
                      {"camera": camera, "constraints": constraints, "roll": roll})
    body.pop("target")
    body.pop("prune_depth")
    body["targets"] = [_target(t) for t in targets]
    body["seed"] = int(seed)
    return body


_S = TypeVar("_S", PlanStatus, CoverageStatus)


def _poll_step(st: PlanStatus | CoverageStatus, progress: ProgressCallback | None,
               last: tuple[float, str] | None, raise_on_failure: bool, deadline: float,
               timeout: float, r: httpx.Response, backoff: float) -> float:
    """One poll of a wait: report progress on a change; -1 once the job is final (raises
    :class:`PlanFailed` for a failed or canceled one with ``raise_on_failure``), else the
    next delay (s); ``TimeoutError`` past ``deadline``."""
    now = (st.progress.fraction, st.progress.stage)
    if progress is not None and now != last:
        progress(*now)
    if st.status.value in FINAL:
        if raise_on_failure and st.status.value != "succeeded":
            raise PlanFailed(st)
        return -1.0
    if time.monotonic() > deadline:
        noun = "coverage" if isinstance(st, CoverageStatus) else "plan"
        raise TimeoutError(f"{noun} {st.id} still {st.status.value} after {timeout} s")
    return min(backoff * 1.5, _retry_after(r, 1.0))


def _retry_after(r: httpx.Response, default: float) -> float:
    try:
        return min(max(float(r.headers.get("Retry-After", default)), 0.05), 5.0)
    except ValueError:
        return default


class Client:
    """Synchronous client.

    Parameters
    ----------
    base_url : str
        Server root, e.g. ``http://127.0.0.1:8000``.
    api_key : str, optional
        Sent as ``Authorization: Bearer``.
    transport : httpx.BaseTransport, optional
        Custom transport (``httpx.MockTransport``, ``httpx.HTTPTransport(retries=...)``).
    timeout : float
        Per-request timeout in seconds.
    """

    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, api_key: str | None = None,
                 transport: httpx.BaseTransport | None = None, timeout: float = 60.0) -> None:
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.http = httpx.Client(base_url=base_url, headers=headers, transport=transport,
                                 timeout=timeout)

    def close(self) -> None:
        """Close the connection pool."""
        self.http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- parts
    def upload_part(self, source: Source, *, filename: str | None = None,
                    units: str | None = None, format: str | None = None) -> PartInfo:
        """Upload a mesh (path, bytes or binary file); the same bytes give the same part."""
        r = _check(self.http.post("/v1/parts", **_upload_request(source, filename, units, format)))
        return PartInfo.model_validate(r.json())

    def get_part(self, part_id: str) -> PartInfo:
        """Describe an uploaded part."""
        return PartInfo.model_validate(_check(self.http.get(f"/v1/parts/{part_id}")).json())

    def faces(self, part_id: str, *, page_size: int = 200) -> Iterator[FaceInfo]:
        """Every planar face of a part (fetched page by page)."""
        cursor: str | None = None
        while True:
            params: dict[str, Any] = {"limit": page_size}
            if cursor:
                params["cursor"] = cursor
            page = FacePage.model_validate(
                _check(self.http.get(f"/v1/parts/{part_id}/faces", params=params)).json())
            yield from page.items
            if not page.next_cursor:
                return
            cursor = page.next_cursor

    def part_glb(self, part_id: str, path: str | os.PathLike[str] | None = None) -> bytes:
        """The part as binary glTF (optionally also written to ``path``)."""
        data = _check(self.http.get(f"/v1/parts/{part_id}/mesh.glb")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    # -- plans
    def submit(self, part_id: str, *, face_id: int | None = None,
               polygon: Sequence[Sequence[float]] | None = None,
               holes: Sequence[Sequence[Sequence[float]]] = (), workspace: Any = None,
               prune_depth: int | None = None, occluder_part_ids: Sequence[str] = (),
               camera: Any = None, constraints: Mapping[str, Any] | None = None,
               roll: float | None = None, viewpoints: bool | None = None,
               idempotency_key: str | None = None, retries: int = 2) -> PlanStatus:
        """Submit a plan for a face id or a polygon target. ``camera`` (a
        ``planner.camera.Camera`` or its ``to_dict()``), ``constraints``, ``roll`` and
        ``viewpoints`` ask for viewpoints too. Retries on network errors with the same
        ``Idempotency-Key`` (a random one unless given), so a retry never makes a second job."""
        body = _plan_body(part_id, face_id, polygon, holes, workspace, prune_depth,
                          occluder_part_ids, {"camera": camera, "constraints": constraints,
                                              "roll": roll, "viewpoints": viewpoints})
        return PlanStatus.model_validate(
            self._post_job("/v1/plans", body, idempotency_key, retries).json())

    def _post_job(self, path: str, body: dict[str, Any], idempotency_key: str | None,
                  retries: int) -> httpx.Response:
        """POST a job body, retried on network errors with one Idempotency-Key."""
        headers = {"Idempotency-Key": idempotency_key or uuid.uuid4().hex}
        for attempt in range(retries + 1):
            try:
                r = self.http.post(path, json=body, headers=headers)
                break
            except httpx.TransportError:
                if attempt == retries:
                    raise
                time.sleep(0.2 * 2 ** attempt)
        return _check(r)

    def get_plan(self, plan_id: str) -> PlanStatus:
        """Status, progress, timings and error of a plan."""
        return PlanStatus.model_validate(_check(self.http.get(f"/v1/plans/{plan_id}")).json())

    def _pages(self, path: str, page_model: Any, status: str | Sequence[str] | None,
               page_size: int) -> Iterator[Any]:
        """The items of every page of the listing at ``path`` (newest first)."""
        cursor: str | None = None
        while True:
            page = page_model.model_validate(
                _check(self.http.get(path, params=_list_params(status, page_size, cursor))).json())
            yield from page.items
            if not page.next_cursor:
                return
            cursor = page.next_cursor

    def plans(self, *, status: str | Sequence[str] | None = None,
              page_size: int = 50) -> Iterator[PlanStatus]:
        """Your plans, newest first, optionally only in the given state(s)."""
        return self._pages("/v1/plans", PlanPage, status, page_size)

    def cancel(self, plan_id: str) -> PlanStatus:
        """Cancel a queued or running plan (idempotent)."""
        return PlanStatus.model_validate(
            _check(self.http.post(f"/v1/plans/{plan_id}/cancel")).json())

    def delete_part(self, part_id: str) -> None:
        """Delete a part and its files (ApiError 409 while a live plan uses it)."""
        _check(self.http.delete(f"/v1/parts/{part_id}"))

    def delete_plan(self, plan_id: str) -> None:
        """Delete a finished plan and its files (ApiError 409 while it is queued or running)."""
        _check(self.http.delete(f"/v1/plans/{plan_id}"))

    def wait(self, plan_id: str, *, timeout: float = 900.0, poll_interval: float | None = None,
             progress: ProgressCallback | None = None, raise_on_failure: bool = True) -> PlanStatus:
        """Poll until the plan is final; ``progress(fraction, stage)`` on every change.
        Raises :class:`PlanFailed` for failed/canceled plans (unless ``raise_on_failure`` is
        False) and ``TimeoutError`` after ``timeout`` seconds."""
        return self._wait(f"/v1/plans/{plan_id}", PlanStatus, timeout, poll_interval, progress,
                          raise_on_failure)

    def _wait(self, path: str, model: type[_S], timeout: float, poll_interval: float | None,
              progress: ProgressCallback | None, raise_on_failure: bool) -> _S:
        """Poll the job status at ``path`` until it is final (see :meth:`wait`)."""
        deadline = time.monotonic() + timeout
        last: tuple[float, str] | None = None
        backoff = 0.05  # fast first polls for small jobs, then up to the server's Retry-After
        while True:
            r = _check(self.http.get(path))
            st = model.model_validate(r.json())
            backoff = _poll_step(st, progress, last, raise_on_failure, deadline, timeout, r, backoff)
            if backoff < 0:
                return st
            last = (st.progress.fraction, st.progress.stage)
            time.sleep(poll_interval if poll_interval is not None else backoff)

    def result(self, plan_id: str) -> PlanResult:
        """The result JSON of a succeeded plan."""
        return PlanResult.model_validate(
            _check(self.http.get(f"/v1/plans/{plan_id}/result")).json())

    def regions_glb(self, plan_id: str, path: str | os.PathLike[str] | None = None) -> bytes:
        """The plan's regions as binary glTF (optionally also written to ``path``)."""
        data = _check(self.http.get(f"/v1/plans/{plan_id}/regions.glb")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    def viewpoint_image(self, plan_id: str, viewpoint_id: str,
                        path: str | os.PathLike[str] | None = None) -> bytes:
        """PNG of what the plan's camera sees from a viewpoint (optionally written to ``path``)."""
        data = _check(self.http.get(
            f"/v1/plans/{plan_id}/viewpoints/{viewpoint_id}/image.png")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    def robots(self) -> list[dict[str, Any]]:
        """The robot descriptions (GET /v1/robots)."""
        return list(_check(self.http.get("/v1/robots")).json()["items"])

    def hand_eye(self, pairs: Sequence[Mapping[str, Any]], method: str = "tsai") -> dict[str, Any]:
        """Hand-eye calibration from ``[{"gripper2base", "target2camera"}, ...]`` (4 x 4 lists)."""
        return dict(_check(self.http.post("/v1/calibrations/hand-eye",
                                          json={"pairs": list(pairs), "method": method})).json())

    def localize(self, body: Mapping[str, Any]) -> dict[str, Any]:
        """Object localization (POST /v1/localizations)."""
        return dict(_check(self.http.post("/v1/localizations", json=dict(body))).json())

    def robot_program(self, plan_id: str, robot: str = "crr", *,
                      object2world: Any = None, camera2gripper: Any = None) -> dict[str, Any]:
        """The joint program for a plan's viewpoints (4 x 4 matrices as nested lists/arrays):
        ``controllers[i]["joint_trajectory"]`` is a ROS 2 ``trajectory_msgs/msg/JointTrajectory``."""
        return dict(_check(self.http.get(f"/v1/plans/{plan_id}/robot-program",
                                         params=_program_params(robot, object2world,
                                                                camera2gripper))).json())

    def robot_file(self, robot: str = "crr", kind: str = "urdf", *, camera2gripper: Any = None,
                   camera: bool = True, path: str | Path | None = None) -> str:
        """The robot's URDF (``kind="urdf"``) or SRDF (``"srdf"``) as text (GET
        /v1/robots/{robot}/urdf|srdf), also written to ``path`` when given."""
        text = _check(self.http.get(f"/v1/robots/{robot}/{_robot_file_kind(kind)}",
                                    params=_file_params(camera2gripper, camera))).text
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    # -- coverages (issue 17)
    def submit_coverage(self, part_id: str, targets: Sequence[Any], *, workspace: Any = None,
                        occluder_part_ids: Sequence[str] = (), camera: Any = None,
                        constraints: Mapping[str, Any] | None = None, roll: float | None = None,
                        seed: int = 0, idempotency_key: str | None = None,
                        retries: int = 2) -> CoverageStatus:
        """Submit a coverage of 2-30 ``targets``, each a face id (int), a ``{"face_id"}`` or
        ``{"polygon", "holes"}`` mapping, or a polygon ((n, 3) part units, counter-clockwise
        from the front); result indices are into this order. ``workspace``, ``camera``,
        ``constraints``, retries and the Idempotency-Key as in :meth:`submit`."""
        body = _coverage_body(part_id, targets, workspace, occluder_part_ids, camera,
                              constraints, roll, seed)
        return CoverageStatus.model_validate(
            self._post_job("/v1/coverages", body, idempotency_key, retries).json())

    def get_coverage(self, coverage_id: str) -> CoverageStatus:
        """Status, progress, timings and error of a coverage."""
        return CoverageStatus.model_validate(
            _check(self.http.get(f"/v1/coverages/{coverage_id}")).json())

    def coverages(self, *, status: str | Sequence[str] | None = None,
                  page_size: int = 50) -> Iterator[CoverageStatus]:
        """Your coverages, newest first, optionally only in the given state(s)."""
        return self._pages("/v1/coverages", CoveragePage, status, page_size)

    def wait_coverage(self, coverage_id: str, *, timeout: float = 900.0,
                      poll_interval: float | None = None, progress: ProgressCallback | None = None,
                      raise_on_failure: bool = True) -> CoverageStatus:
        """Poll until the coverage is final (as :meth:`wait` does for a plan)."""
        return self._wait(f"/v1/coverages/{coverage_id}", CoverageStatus, timeout,
                          poll_interval, progress, raise_on_failure)

    def cancel_coverage(self, coverage_id: str) -> CoverageStatus:
        """Cancel a queued or running coverage (idempotent)."""
        return CoverageStatus.model_validate(
            _check(self.http.post(f"/v1/coverages/{coverage_id}/cancel")).json())

    def delete_coverage(self, coverage_id: str) -> None:
        """Delete a finished coverage and its files (ApiError 409 while it is live)."""
        _check(self.http.delete(f"/v1/coverages/{coverage_id}"))

    def coverage_result(self, coverage_id: str) -> CoverageResult:
        """The result of a succeeded coverage: views (position, camera2object, targets),
        the set cover's status, unseen targets with reasons."""
        return CoverageResult.model_validate(
            _check(self.http.get(f"/v1/coverages/{coverage_id}/result")).json())

    def coverage_glb(self, coverage_id: str, path: str | os.PathLike[str] | None = None) -> bytes:
        """The coverage as binary glTF, a node per view (optionally also written to ``path``)."""
        data = _check(self.http.get(f"/v1/coverages/{coverage_id}/coverage.glb")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    def coverage_robot_program(self, coverage_id: str, robot: str = "crr", *,
                               object2world: Any = None, camera2gripper: Any = None) -> dict[str, Any]:
        """The joint program of the coverage's tour (views in the order of least travel
        time, ``tour``), as :meth:`robot_program` for a plan."""
        return dict(_check(self.http.get(f"/v1/coverages/{coverage_id}/robot-program",
                                         params=_program_params(robot, object2world,
                                                                camera2gripper))).json())


def _robot_file_kind(kind: str) -> str:
    if kind not in ("urdf", "srdf"):
        raise ValueError(f"kind must be 'urdf' or 'srdf', got {kind!r}")
    return kind


def _file_params(camera2gripper: Any, camera: bool) -> dict[str, str]:
    """Query parameters of GET /v1/robots/{name}/urdf|srdf."""
    params = {k: v for k, v in _program_params("", None, camera2gripper).items() if k != "robot"}
    params["camera"] = "true" if camera else "false"
    return params


def _program_params(robot: str, object2world: Any, camera2gripper: Any) -> dict[str, str]:
    """Query parameters of GET .../robot-program (matrices as 16 comma-separated numbers)."""
    import numpy as np

    params = {"robot": robot}
    for name, m in (("object2world", object2world), ("camera2gripper", camera2gripper)):
        if m is not None:
            params[name] = ",".join(repr(float(x)) for x in np.asarray(m, float).reshape(16))
    return params


class AsyncClient:
    """Asynchronous client; the same methods as :class:`Client`, as coroutines (``faces`` and
    ``plans`` are async iterators)."""

    def __init__(self, base_url: str = "http://127.0.0.1:8000", *, api_key: str | None = None,
                 transport: httpx.AsyncBaseTransport | None = None, timeout: float = 60.0) -> None:
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.http = httpx.AsyncClient(base_url=base_url, headers=headers, transport=transport,
                                      timeout=timeout)

    async def aclose(self) -> None:
        """Close the connection pool."""
        await self.http.aclose()

    async def __aenter__(self) -> "AsyncClient":
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def upload_part(self, source: Source, *, filename: str | None = None,
                          units: str | None = None, format: str | None = None) -> PartInfo:
        """See :meth:`Client.upload_part`."""
        r = _check(await self.http.post("/v1/parts",
                                        **_upload_request(source, filename, units, format)))
        return PartInfo.model_validate(r.json())

    async def get_part(self, part_id: str) -> PartInfo:
        """See :meth:`Client.get_part`."""
        return PartInfo.model_validate(_check(await self.http.get(f"/v1/parts/{part_id}")).json())

    async def faces(self, part_id: str, *, page_size: int = 200) -> AsyncIterator[FaceInfo]:
        """See :meth:`Client.faces`."""
        cursor: str | None = None
        while True:
            params: dict[str, Any] = {"limit": page_size}
            if cursor:
                params["cursor"] = cursor
            r = _check(await self.http.get(f"/v1/parts/{part_id}/faces", params=params))
            page = FacePage.model_validate(r.json())
            for f in page.items:
                yield f
            if not page.next_cursor:
                return
            cursor = page.next_cursor

    async def part_glb(self, part_id: str, path: str | os.PathLike[str] | None = None) -> bytes:
        """See :meth:`Client.part_glb`."""
        data = _check(await self.http.get(f"/v1/parts/{part_id}/mesh.glb")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    async def submit(self, part_id: str, *, face_id: int | None = None,
                     polygon: Sequence[Sequence[float]] | None = None,
                     holes: Sequence[Sequence[Sequence[float]]] = (), workspace: Any = None,
                     prune_depth: int | None = None, occluder_part_ids: Sequence[str] = (),
                     camera: Any = None, constraints: Mapping[str, Any] | None = None,
                     roll: float | None = None, viewpoints: bool | None = None,
                     idempotency_key: str | None = None, retries: int = 2) -> PlanStatus:
        """See :meth:`Client.submit`."""
        body = _plan_body(part_id, face_id, polygon, holes, workspace, prune_depth,
                          occluder_part_ids, {"camera": camera, "constraints": constraints,
                                              "roll": roll, "viewpoints": viewpoints})
        return PlanStatus.model_validate(
            (await self._post_job("/v1/plans", body, idempotency_key, retries)).json())

    async def _post_job(self, path: str, body: dict[str, Any], idempotency_key: str | None,
                        retries: int) -> httpx.Response:
        """See :meth:`Client._post_job`."""
        headers = {"Idempotency-Key": idempotency_key or uuid.uuid4().hex}
        for attempt in range(retries + 1):
            try:
                r = await self.http.post(path, json=body, headers=headers)
                break
            except httpx.TransportError:
                if attempt == retries:
                    raise
                await asyncio.sleep(0.2 * 2 ** attempt)
        return _check(r)

    async def get_plan(self, plan_id: str) -> PlanStatus:
        """See :meth:`Client.get_plan`."""
        return PlanStatus.model_validate(
            _check(await self.http.get(f"/v1/plans/{plan_id}")).json())

    async def _pages(self, path: str, page_model: Any, status: str | Sequence[str] | None,
                     page_size: int) -> AsyncIterator[Any]:
        """See :meth:`Client._pages`."""
        cursor: str | None = None
        while True:
            r = await self.http.get(path, params=_list_params(status, page_size, cursor))
            page = page_model.model_validate(_check(r).json())
            for item in page.items:
                yield item
            if not page.next_cursor:
                return
            cursor = page.next_cursor

    def plans(self, *, status: str | Sequence[str] | None = None,
              page_size: int = 50) -> AsyncIterator[PlanStatus]:
        """See :meth:`Client.plans`."""
        return self._pages("/v1/plans", PlanPage, status, page_size)

    async def cancel(self, plan_id: str) -> PlanStatus:
        """See :meth:`Client.cancel`."""
        return PlanStatus.model_validate(
            _check(await self.http.post(f"/v1/plans/{plan_id}/cancel")).json())

    async def delete_part(self, part_id: str) -> None:
        """See :meth:`Client.delete_part`."""
        _check(await self.http.delete(f"/v1/parts/{part_id}"))

    async def delete_plan(self, plan_id: str) -> None:
        """See :meth:`Client.delete_plan`."""
        _check(await self.http.delete(f"/v1/plans/{plan_id}"))

    async def wait(self, plan_id: str, *, timeout: float = 900.0,
                   poll_interval: float | None = None, progress: ProgressCallback | None = None,
                   raise_on_failure: bool = True) -> PlanStatus:
        """See :meth:`Client.wait`."""
        return await self._wait(f"/v1/plans/{plan_id}", PlanStatus, timeout, poll_interval,
                                progress, raise_on_failure)

    async def _wait(self, path: str, model: type[_S], timeout: float,
                    poll_interval: float | None, progress: ProgressCallback | None,
                    raise_on_failure: bool) -> _S:
        """Poll the job status at ``path`` until it is final (see :meth:`Client.wait`)."""
        deadline = time.monotonic() + timeout
        last: tuple[float, str] | None = None
        backoff = 0.05  # fast first polls for small jobs, then up to the server's Retry-After
        while True:
            r = _check(await self.http.get(path))
            st = model.model_validate(r.json())
            backoff = _poll_step(st, progress, last, raise_on_failure, deadline, timeout, r, backoff)
            if backoff < 0:
                return st
            last = (st.progress.fraction, st.progress.stage)
            await asyncio.sleep(poll_interval if poll_interval is not None else backoff)

    async def result(self, plan_id: str) -> PlanResult:
        """See :meth:`Client.result`."""
        return PlanResult.model_validate(
            _check(await self.http.get(f"/v1/plans/{plan_id}/result")).json())

    async def regions_glb(self, plan_id: str, path: str | os.PathLike[str] | None = None) -> bytes:
        """See :meth:`Client.regions_glb`."""
        data = _check(await self.http.get(f"/v1/plans/{plan_id}/regions.glb")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    async def viewpoint_image(self, plan_id: str, viewpoint_id: str,
                              path: str | os.PathLike[str] | None = None) -> bytes:
        """See :meth:`Client.viewpoint_image`."""
        data = _check(await self.http.get(
            f"/v1/plans/{plan_id}/viewpoints/{viewpoint_id}/image.png")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    async def robots(self) -> list[dict[str, Any]]:
        """See :meth:`Client.robots`."""
        return list(_check(await self.http.get("/v1/robots")).json()["items"])

    async def hand_eye(self, pairs: Sequence[Mapping[str, Any]],
                       method: str = "tsai") -> dict[str, Any]:
        """See :meth:`Client.hand_eye`."""
        return dict(_check(await self.http.post(
            "/v1/calibrations/hand-eye", json={"pairs": list(pairs), "method": method})).json())

    async def localize(self, body: Mapping[str, Any]) -> dict[str, Any]:
        """See :meth:`Client.localize`."""
        return dict(_check(await self.http.post("/v1/localizations", json=dict(body))).json())

    async def robot_program(self, plan_id: str, robot: str = "crr", *,
                            object2world: Any = None, camera2gripper: Any = None) -> dict[str, Any]:
        """See :meth:`Client.robot_program`."""
        return dict(_check(await self.http.get(
            f"/v1/plans/{plan_id}/robot-program",
            params=_program_params(robot, object2world, camera2gripper))).json())

    async def robot_file(self, robot: str = "crr", kind: str = "urdf", *, camera2gripper: Any = None,
                         camera: bool = True, path: str | Path | None = None) -> str:
        """See :meth:`Client.robot_file`."""
        text = (_check(await self.http.get(f"/v1/robots/{robot}/{_robot_file_kind(kind)}",
                                           params=_file_params(camera2gripper, camera)))).text
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    async def submit_coverage(self, part_id: str, targets: Sequence[Any], *,
                              workspace: Any = None, occluder_part_ids: Sequence[str] = (),
                              camera: Any = None, constraints: Mapping[str, Any] | None = None,
                              roll: float | None = None, seed: int = 0,
                              idempotency_key: str | None = None,
                              retries: int = 2) -> CoverageStatus:
        """See :meth:`Client.submit_coverage`."""
        body = _coverage_body(part_id, targets, workspace, occluder_part_ids, camera,
                              constraints, roll, seed)
        return CoverageStatus.model_validate(
            (await self._post_job("/v1/coverages", body, idempotency_key, retries)).json())

    async def get_coverage(self, coverage_id: str) -> CoverageStatus:
        """See :meth:`Client.get_coverage`."""
        return CoverageStatus.model_validate(
            _check(await self.http.get(f"/v1/coverages/{coverage_id}")).json())

    def coverages(self, *, status: str | Sequence[str] | None = None,
                  page_size: int = 50) -> AsyncIterator[CoverageStatus]:
        """See :meth:`Client.coverages`."""
        return self._pages("/v1/coverages", CoveragePage, status, page_size)

    async def wait_coverage(self, coverage_id: str, *, timeout: float = 900.0,
                            poll_interval: float | None = None,
                            progress: ProgressCallback | None = None,
                            raise_on_failure: bool = True) -> CoverageStatus:
        """See :meth:`Client.wait_coverage`."""
        return await self._wait(f"/v1/coverages/{coverage_id}", CoverageStatus, timeout,
                                poll_interval, progress, raise_on_failure)

    async def cancel_coverage(self, coverage_id: str) -> CoverageStatus:
        """See :meth:`Client.cancel_coverage`."""
        return CoverageStatus.model_validate(
            _check(await self.http.post(f"/v1/coverages/{coverage_id}/cancel")).json())

    async def delete_coverage(self, coverage_id: str) -> None:
        """See :meth:`Client.delete_coverage`."""
        _check(await self.http.delete(f"/v1/coverages/{coverage_id}"))

    async def coverage_result(self, coverage_id: str) -> CoverageResult:
        """See :meth:`Client.coverage_result`."""
        return CoverageResult.model_validate(
            _check(await self.http.get(f"/v1/coverages/{coverage_id}/result")).json())

    async def coverage_glb(self, coverage_id: str,
                           path: str | os.PathLike[str] | None = None) -> bytes:
        """See :meth:`Client.coverage_glb`."""
        data = _check(await self.http.get(f"/v1/coverages/{coverage_id}/coverage.glb")).content
        if path is not None:
            Path(path).write_bytes(data)
        return data

    async def coverage_robot_program(self, coverage_id: str, robot: str = "crr", *,
                                     object2world: Any = None,
                                     camera2gripper: Any = None) -> dict[str, Any]:
        """See :meth:`Client.coverage_robot_program`."""
        return dict(_check(await self.http.get(
            f"/v1/coverages/{coverage_id}/robot-program",
            params=_program_params(robot, object2world, camera2gripper))).json())
