"""A client generated from the live server's /openapi.json by openapi-python-client, as an
integrator would, used as-is: generation gives no warning (every response kept, binary
downloads included), no operation needs an authenticated client when the server has no API
keys, and the Figure-9 flow runs through it in strict mode (unexpected statuses raise).
On the shared server."""

from __future__ import annotations

import importlib
import subprocess
import sys
import time
from io import BytesIO
from pathlib import Path

import httpx
import numpy as np

import planner.scenes
from service.testing import ServerProcess
from tests.service.helpers import console_script


def _generator() -> list[str]:
    return console_script("openapi-python-client", "the client generator")


def test_generated_client_runs_the_figure9_flow(tmp_path: Path, server: ServerProcess,
                                                 fig9_stl: bytes) -> None:
    _, target, ws = planner.scenes.figure9()
    stl, srv = fig9_stl, server
    spec = tmp_path / "openapi.json"
    spec.write_bytes(httpx.get(srv.url + "/openapi.json", timeout=30).content)
    out = tmp_path / "gen"
    run = subprocess.run(_generator() + ["generate", "--path", str(spec), "--meta", "none",
                                         "--output-path", str(out), "--fail-on-warning"],
                         capture_output=True, text=True, timeout=300, cwd=tmp_path)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-8000:]
    assert "WARNING" not in log and "Unsupported" not in log, log[-8000:]
    sys.path.insert(0, str(out.parent))
    try:
        pkg = out.name
        for name in list(sys.modules):
            if name == pkg or name.startswith(pkg + "."):
                del sys.modules[name]
        gen = importlib.import_module(pkg)
        api = {m: importlib.import_module(f"{pkg}.api.{m}") for m in ("parts", "plans")}
        models = importlib.import_module(f"{pkg}.models")
        types = importlib.import_module(f"{pkg}.types")
        ops = {name: importlib.import_module(f"{pkg}.api.{group}.{name}") for group, names in (
            ("parts", ("upload_part", "get_faces", "get_part_glb")),
            ("plans", ("submit_plan", "get_plan", "get_result", "get_regions_glb")))
            for name in names}
        assert api
        client = gen.Client(base_url=srv.url, raise_on_unexpected_status=True,
                            timeout=httpx.Timeout(60.0))
        with client:
            r = ops["upload_part"].sync_detailed(
                client=client, body=types.File(payload=BytesIO(stl), file_name="f9.stl",
                                               mime_type="application/octet-stream"),
                filename="figure9.stl", units="mm")
            assert r.status_code in (200, 201), r.content  # 200: the shared server knows the part
            info = r.parsed
            assert isinstance(info, models.PartInfo) and info.face_count > 0
            page = ops["get_faces"].sync(info.id, client=client, limit=1000)
            assert isinstance(page, models.FacePage) and page.total == info.face_count
            top = min(page.items, key=lambda f: np.linalg.norm(
                np.array(f.centroid) - target.centroid) - 1e3 * (f.normal[2] > 0.99))
            body = models.PlanRequest(
                part_id=info.id, target=models.FaceTarget(face_id=top.id),
                workspace=models.WorkspaceBox(min_=ws.lo.tolist(), max_=ws.hi.tolist()))
            st = ops["submit_plan"].sync(client=client, body=body)
            assert isinstance(st, models.PlanStatus), st
            deadline = time.monotonic() + 120
            while st.status.value not in ("succeeded", "failed", "canceled"):
                assert time.monotonic() < deadline
                time.sleep(0.1)
                st = ops["get_plan"].sync(st.id, client=client)
            assert st.status.value == "succeeded", st
            res = ops["get_result"].sync(st.id, client=client)
            assert isinstance(res, models.PlanResult)
            # one viewing-region component through each hole of the enclosure's top
            assert len(res.visible_region.components) == 2
            assert res.stats.timings_s["total"] > 0
            for op, ident in (("get_regions_glb", st.id), ("get_part_glb", info.id)):
                glb = ops[op].sync(ident, client=client)
                assert isinstance(glb, types.File), op
                assert glb.payload.read(4) == b"glTF", op
    finally:
        sys.path.remove(str(out.parent))
