"""The API's shared objects are FastAPI dependencies (service.api.deps): a test can replace the
store or the caller's owner with ``app.dependency_overrides`` and every route, and every
dependency built on them (an owned part), sees the replacement."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any, Awaitable, Callable

import httpx

from service.api import create_app
from service.api.deps import get_owner, get_store
from service.config import Settings
from service.executor import Executor
from service.store import JobStore, PartRecord, SqlJobStore


class IdleExecutor(Executor):
    """Runs nothing: these tests only read."""

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def notify(self) -> None:
        pass

    def cancel(self, job_id: str) -> None:
        pass

    def health(self) -> tuple[bool, str]:
        return True, "idle"


class DownStore(SqlJobStore):
    """A store whose database does not answer."""

    def ping(self) -> None:
        raise ConnectionError("database on fire")


def _part(owner: str) -> PartRecord:
    return PartRecord(id="prt_override", owner=owner, sha256="0" * 64, filename="p.stl",
                      format="stl", units="mm", size_bytes=10, triangle_count=12,
                      vertex_count=8, face_count=6, bounds=[[0, 0, 0], [1, 1, 1]],
                      watertight=True, created_at=time.time())


def _run(app: Any, body: Callable[[httpx.AsyncClient], Awaitable[None]]) -> None:
    async def main() -> None:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            await body(c)

    asyncio.run(main())


def test_overriding_the_owner_changes_whose_parts_a_request_sees(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    store.add_part(_part("key_someone_else"))
    app = create_app(settings, store=store, executor=IdleExecutor())

    async def body(c: httpx.AsyncClient) -> None:
        r = await c.get("/v1/parts/prt_override")
        assert r.status_code == 404 and r.json()["kind"] == "unknown_part"
        app.dependency_overrides[get_owner] = lambda: "key_someone_else"
        r = await c.get("/v1/parts/prt_override")
        assert r.status_code == 200, r.text
        assert r.json()["id"] == "prt_override" and r.json()["face_count"] == 6
        app.dependency_overrides.clear()
        assert (await c.get("/v1/parts/prt_override")).status_code == 404

    _run(app, body)
    store.dispose()


def test_overriding_the_store_reaches_readiness(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    down = DownStore(settings.database_url)
    app = create_app(settings, store=store, executor=IdleExecutor())

    def down_store() -> JobStore:
        return down

    async def body(c: httpx.AsyncClient) -> None:
        assert (await c.get("/readyz")).json()["checks"] == {"store": "ok", "executor": "idle"}
        app.dependency_overrides[get_store] = down_store
        r = await c.get("/readyz")
        assert r.status_code == 503
        assert r.headers["content-type"].startswith("application/problem+json")
        assert r.json()["kind"] == "store_down" and "database on fire" in r.json()["detail"]

    _run(app, body)
    store.dispose()
    down.dispose()
