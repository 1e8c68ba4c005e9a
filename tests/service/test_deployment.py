"""The deployment files (issue 14): ``compose.yaml`` against the Compose Specification's JSON
schema (tests/data/compose/, see its SOURCE.txt) and against what a scaled-out visplan needs;
the Dockerfile pinned by ``constraints.txt`` with a numeric non-root user. No Docker engine
runs here: these files are validated, not started (docs/service.md says so)."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys

import jsonschema
import pytest
import tomllib
import yaml

from tests import ROOT, TESTS_DIR

COMPOSE = yaml.safe_load((ROOT / "compose.yaml").read_text())
SCHEMA = json.loads((TESTS_DIR / "data" / "compose" / "compose-spec.json").read_text())


def test_compose_file_follows_the_compose_specification() -> None:
    jsonschema.Draft7Validator.check_schema(SCHEMA)
    jsonschema.validate(COMPOSE, SCHEMA, cls=jsonschema.Draft7Validator)
    # the validator catches what it should: a misspelt key is refused
    bad = {**COMPOSE, "services": {**COMPOSE["services"],
                                   "api1": {**COMPOSE["services"]["api1"], "helthcheck": {}}}}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, SCHEMA, cls=jsonschema.Draft7Validator)


def _role(service: dict) -> str:
    cmd = service.get("command") or []
    return cmd[0] if cmd else ""


def test_compose_runs_two_apis_two_workers_postgres_and_redis_each_with_a_health_check() -> None:
    services = COMPOSE["services"]
    apis = [n for n, s in services.items() if _role(s) == "serve"]
    workers = [n for n, s in services.items() if _role(s) == "worker"]
    assert len(apis) == 2 and len(workers) == 2, services.keys()
    assert services["postgres"]["image"].startswith("postgres:")
    assert services["redis"]["image"].startswith("redis:")
    for name, s in services.items():
        assert s.get("healthcheck", {}).get("test"), f"{name} has no health check"
    for name in apis + workers:
        s = services[name]
        env = s["environment"]
        assert env["VISPLAN_EXECUTOR"] == "celery", name
        assert env["VISPLAN_DATABASE_URL"].startswith("postgresql://") and "@postgres:" in env["VISPLAN_DATABASE_URL"]
        assert env["VISPLAN_BROKER_URL"].startswith("redis://redis:")
        # no shared disk: no volume of theirs is mounted into another service
        assert not s.get("volumes"), f"{name} mounts {s.get('volumes')}"
        deps = s["depends_on"]
        assert deps["postgres"]["condition"] == deps["redis"]["condition"] == "service_healthy"
    for name in apis:
        assert "--executor" in services[name]["command"] and "celery" in services[name]["command"]
        assert "/readyz" in " ".join(services[name]["healthcheck"]["test"])
    assert len({tuple(services[n]["ports"]) for n in apis}) == 2  # each on its own host port
    assert "pgdata" in COMPOSE["volumes"]
    assert any(v.startswith("pgdata:") for v in services["postgres"]["volumes"])


def test_compose_commands_are_ones_visplan_accepts() -> None:
    """Every visplan command line in compose.yaml parses (the CLI's own parser)."""
    from service.cli import build_parser

    for name, s in COMPOSE["services"].items():
        if _role(s) in ("serve", "worker"):
            args = build_parser().parse_args(s["command"])
            assert args.command == _role(s), name


DOCKERFILE = (ROOT / "Dockerfile").read_text()


def test_dockerfile_is_pinned_and_runs_as_a_numeric_non_root_user() -> None:
    base = re.search(r"^FROM\s+(\S+)", DOCKERFILE, re.M)
    assert base and re.fullmatch(r"python:\d+\.\d+\.\d+-slim-\w+", base.group(1)), base
    user = re.findall(r"^USER\s+(\S+)", DOCKERFILE, re.M)
    assert user and re.fullmatch(r"[1-9]\d*:[1-9]\d*", user[-1]), user
    install = [line for line in DOCKERFILE.splitlines() if "pip install" in line]
    assert install and all("-c constraints.txt" in line for line in install), install
    assert "COPY pyproject.toml README.md constraints.txt" in DOCKERFILE


def test_constraints_pin_every_dependency_of_the_image() -> None:
    lines = [ln.strip() for ln in (ROOT / "constraints.txt").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    pins = {}
    for ln in lines:
        name, sep, version = ln.partition("==")
        assert sep and version, f"not pinned: {ln}"
        pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = list(meta["dependencies"])
    for extra in ("step", "postgres", "celery"):
        wanted += meta["optional-dependencies"][extra]
    for req in wanted:
        name = re.sub(r"[-_.]+", "-", re.split(r"[\[<>=!~; ]", req, maxsplit=1)[0]).lower()
        assert name in pins, f"{req} is not pinned in constraints.txt"
    # and pip accepts the set: the image's install resolves with these pins
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--dry-run", "-q", "-c",
                        str(ROOT / "constraints.txt"), f"{ROOT}[step,postgres,celery]"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]


def test_dockerfile_entrypoint_serves_by_default() -> None:
    entry = json.loads(re.search(r"^ENTRYPOINT\s+(\[.*\])", DOCKERFILE, re.M).group(1))
    cmd = json.loads(re.search(r"^CMD\s+(\[.*\])", DOCKERFILE, re.M).group(1))
    assert entry == ["visplan"]
    from service.cli import build_parser

    assert build_parser().parse_args(cmd).command == "serve"
    assert shlex.join(cmd).startswith("serve --host 0.0.0.0")
