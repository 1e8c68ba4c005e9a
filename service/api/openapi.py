"""The OpenAPI document: FastAPI's, with every 4xx/5xx as a Problem, response links, and
security only where this server's settings ask for credentials."""

from typing import Any, Callable

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from service.config import Settings
from service.models import Problem
from service.problems import PROBLEM_MEDIA_TYPE


def openapi_document(app: FastAPI, settings: Settings) -> dict[str, Any]:
    """The document of ``app`` as configured by ``settings``."""
    schema = get_openapi(title=app.title, version=app.version, description=app.description,
                         routes=app.routes)
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    comps["Problem"] = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    comps.pop("HTTPValidationError", None)
    comps.pop("ValidationError", None)
    for path_item in schema.get("paths", {}).values():
        for op in path_item.values():
            for code, resp in op.get("responses", {}).items():
                if str(code)[0] in "45":
                    resp["content"] = {PROBLEM_MEDIA_TYPE: {
                        "schema": {"$ref": "#/components/schemas/Problem"}}}
    part_links = {name: {"operationId": op, "parameters": {"part_id": "$response.body#/id"}}
                  for name, op in (("GetPart", "get_part"), ("ListFaces", "get_faces"),
                                   ("GetPartMesh", "get_part_glb"))}
    plan_links = {name: {"operationId": op, "parameters": {"plan_id": "$response.body#/id"}}
                  for name, op in (("GetPlan", "get_plan"), ("CancelPlan", "cancel_plan"),
                                   ("GetResult", "get_result"),
                                   ("GetRegionsGlb", "get_regions_glb"))}
    coverage_links = {name: {"operationId": op,
                             "parameters": {"coverage_id": "$response.body#/id"}}
                      for name, op in (("GetCoverage", "get_coverage"),
                                       ("CancelCoverage", "cancel_coverage"),
                                       ("GetCoverageResult", "get_coverage_result"),
                                       ("GetCoverageGlb", "get_coverage_glb"),
                                       ("GetCoverageRobotProgram", "get_coverage_robot_program"))}
    paths = schema.get("paths", {})
    for code in ("200", "201"):
        paths["/v1/parts"]["post"]["responses"][code]["links"] = part_links
    paths["/v1/plans"]["post"]["responses"]["202"]["links"] = plan_links
    for path, op in (("/v1/plans/{plan_id}", "get"), ("/v1/plans/{plan_id}/cancel", "post")):
        paths[path][op]["responses"]["200" if op == "get" else "202"]["links"] = {
            k: v for k, v in plan_links.items() if k != "GetPlan" or op == "post"}
    paths["/v1/coverages"]["post"]["responses"]["202"]["links"] = coverage_links
    for path, op in (("/v1/coverages/{coverage_id}", "get"),
                     ("/v1/coverages/{coverage_id}/cancel", "post")):
        paths[path][op]["responses"]["200" if op == "get" else "202"]["links"] = {
            k: v for k, v in coverage_links.items() if k != "GetCoverage" or op == "post"}
    # the document describes this server: with no API keys (or no metrics key) nothing
    # needs credentials, so no operation declares a security requirement
    comps_root = schema.get("components", {})
    schemes = comps_root.get("securitySchemes", {})
    drop = set()
    if not settings.api_keys:
        drop.add("HTTPBearer")
    if not settings.metrics_key:
        drop.add("MetricsKey")
    for path_item in schema.get("paths", {}).values():
        for op in path_item.values():
            if "security" in op:
                op["security"] = [req for req in op["security"] if not (set(req) & drop)]
                if not op["security"]:
                    del op["security"]
    for name in drop:
        schemes.pop(name, None)
    if not schemes:
        comps_root.pop("securitySchemes", None)
    return schema


def install_openapi(app: FastAPI, settings: Settings) -> None:
    """Serve :func:`openapi_document` (built once, on first request) as ``app.openapi()``."""

    def openapi() -> dict[str, Any]:
        if not app.openapi_schema:
            app.openapi_schema = openapi_document(app, settings)
        return app.openapi_schema

    setter: Callable[[], dict[str, Any]] = openapi
    app.openapi = setter  # type: ignore[method-assign]
