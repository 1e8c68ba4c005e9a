"""schemathesis against the live server's /openapi.json: no 5xx, every status code, content
type, header and body as documented. Path ids are pinned to a real part and a real finished
plan so that the success responses (not only 404s) are checked against their schemas; the
number of generated examples per operation is bounded."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Iterator

import httpx
import pytest

import planner.scenes
from service.testing import ServerProcess
from tests.service.helpers import console_script, wait_final

MAX_EXAMPLES = 25
CHECKS = ",".join([
    "not_a_server_error", "status_code_conformance", "content_type_conformance",
    "response_headers_conformance", "response_schema_conformance",
])


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of its own: schemathesis calls every operation with generated input, the
    deletes included, so on the shared server it would remove other tests' parts and plans
    (and the pinned part must be new: 201)."""
    data = tmp_path_factory.mktemp("svc-schema") / "data"
    with ServerProcess(data, workers=1) as srv:
        yield srv


def _st_command() -> list[str]:
    """The schemathesis CLI of this interpreter's environment (or of PATH)."""
    return console_script("st", "the schemathesis CLI")


def test_openapi_conformance(server: ServerProcess, tmp_path: Path) -> None:
    part, target, ws = planner.scenes.figure9()
    with httpx.Client(base_url=server.url, timeout=60) as http:
        p = http.post("/v1/parts?filename=f9.stl&units=mm",
                      content=bytes(part.mesh.export(file_type="stl")))
        assert p.status_code == 201, p.text
        part_id = p.json()["id"]
        plan_id = http.post("/v1/plans", json={"part_id": part_id,
                                               "target": {"face_id": target.face_id},
                                               "viewpoints": True}).json()["id"]
        coverage_id = http.post("/v1/coverages", json={
            "part_id": part_id, "targets": [{"face_id": target.face_id}, {"polygon": [
                [100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]}]}).json()["id"]
        assert wait_final(http, plan_id)["status"] == "succeeded", "the seed plan did not finish"
        assert wait_final(http, coverage_id, collection="coverages")["status"] == "succeeded", \
            "the seed coverage did not finish"
    config = tmp_path / "schemathesis.toml"
    config.write_text(f'[parameters]\npart_id = "{part_id}"\nplan_id = "{plan_id}"\n'
                      f'coverage_id = "{coverage_id}"\nname = "crr"\n')
    base = _st_command() + [
        "--config-file", str(config), "--no-color", "run", f"{server.url}/openapi.json",
        "--checks", CHECKS, "--max-examples", str(MAX_EXAMPLES), "--workers", "1",
        "--request-timeout", "60",
        "--seed", "20240501", "--suppress-health-check", "too_slow,filter_too_much",
    ]
    # the deletes last, so that they do not remove the pinned part and plan before the
    # other operations' success responses are checked
    for selection, count in (
            (["--exclude-method", "DELETE", "--phases", "examples,coverage,fuzzing,stateful"], 29),
            (["--include-method", "DELETE", "--phases", "examples,coverage,fuzzing"], 3)):
        run = subprocess.run(base + selection, capture_output=True, text=True, timeout=300,
                             cwd=tmp_path)
        out = run.stdout + run.stderr
        assert run.returncode == 0, out[-15000:]
        assert f"Operations:       {count} selected / 32 total" in out, out[-3000:]
    # the server stayed healthy throughout
    assert httpx.get(f"{server.url}/readyz", timeout=10).status_code == 200
