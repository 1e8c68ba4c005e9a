"""Issue 18: ``/docs`` (Swagger UI) and ``/redoc`` (ReDoc) work with no internet.

Headless Chromium (Debian's, driven by Playwright) opens the pages of a real ``visplan serve``
on loopback with every request that would leave the machine blocked and recorded, and checks
that every operation of ``/openapi.json`` is rendered with the examples of its request body
(each named example; on ``/redoc`` also the upload's multipart and raw-bytes examples, which
Swagger UI shows as a form and a file field) and of each of its responses (JSON, and the
event stream's text), that no request left the machine,
and that the console stayed free of errors. With API keys on, Swagger UI's Authorize takes a
key and "Try it out" runs a call that needs it. Screenshots go to ``out/test-artifacts/``
(``VISPLAN_TEST_ARTIFACTS`` to change).
"""

from __future__ import annotations

import json
from typing import Any, Iterator

import httpx
import pytest
from playwright.sync_api import Page

from service.testing import ServerProcess
from tests.browser import PageWatch, assert_local_only, screenshot, watched_page

pytestmark = pytest.mark.browser

JSON_TYPES = ("application/json", "application/problem+json")
API_KEY = "docs-test-key-7f3a"


# ----------------------------------------------------------------------------- the spec
def resolve(spec: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    """Follow a local ``$ref``."""
    while "$ref" in schema:
        node: Any = spec
        for part in schema["$ref"].lstrip("#/").split("/"):
            node = node[part]
        schema = node
    return schema


def media_examples(spec: dict[str, Any], media: dict[str, Any]) -> list[tuple[str | None, Any]]:
    """The examples a docs page should show for one media type: each named example
    (its summary, or its key), else the media example, else the schema's first example."""
    if media.get("examples"):
        return [(ex.get("summary") or key, ex["value"]) for key, ex in media["examples"].items()]
    if "example" in media:
        return [(None, media["example"])]
    schema = resolve(spec, media.get("schema", {}))
    if schema.get("examples"):
        return [(None, schema["examples"][0])]
    if "example" in schema:
        return [(None, schema["example"])]
    return []


def operations(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """Every operation, with its examples: ``request`` [(name, value)] of its JSON body,
    ``request_media`` [(media type, name, value)] of every body media type, and
    ``responses`` {code: value} of its JSON answers and of its text answers with an
    example (the event stream)."""
    out = []
    for path, item in spec["paths"].items():
        for method, op in item.items():
            request: list[tuple[str | None, Any]] = []
            request_media: list[tuple[str, str | None, Any]] = []
            for ctype, media in op.get("requestBody", {}).get("content", {}).items():
                found = media_examples(spec, media)
                request_media += [(ctype, name, value) for name, value in found]
                if ctype in JSON_TYPES:
                    request += found
            responses: dict[str, Any] = {}
            for code, resp in op.get("responses", {}).items():
                for ctype, media in resp.get("content", {}).items():
                    found = media_examples(spec, media)
                    if found and (ctype in JSON_TYPES or isinstance(found[0][1], str)):
                        responses[code] = found[0][1]  # JSON, or text shown as it is
            out.append({"id": op["operationId"], "tag": (op.get("tags") or ["default"])[0],
                        "method": method, "path": path, "request": request,
                        "request_media": request_media, "responses": responses})
    return out


def shown_json(text: str | None, where: str) -> Any:
    """The JSON a page shows as an example (fails with the text when it is not JSON)."""
    assert text, f"{where}: no example shown"
    try:
        return json.loads(text)
    except ValueError:
        raise AssertionError(f"{where}: the example shown is not JSON: {text[:300]!r}") from None


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of its own, with API keys on (the docs must work there; the shared server
    has them off)."""
    with ServerProcess(tmp_path_factory.mktemp("docs") / "data",
                       env={"VISPLAN_API_KEYS": API_KEY}) as srv:
        yield srv


@pytest.fixture(scope="module")
def spec(server: ServerProcess) -> dict[str, Any]:
    r = httpx.get(server.url + "/openapi.json", timeout=30)
    r.raise_for_status()
    return r.json()  # type: ignore[no-any-return]


@pytest.fixture
def watched(browser: Any) -> Iterator[tuple[Page, PageWatch]]:
    page, watch = watched_page(browser, viewport={"width": 1400, "height": 1000})
    yield page, watch
    page.context.close()


# ----------------------------------------------------------------------------- tests
def test_spec_declares_bearer_auth_and_examples(spec: dict[str, Any]) -> None:
    """Swagger UI shows its Authorize button only for a declared security scheme; every
    /v1 operation must ask for it, and every JSON body the API answers has an example."""
    schemes = spec["components"]["securitySchemes"]
    bearer = [name for name, s in schemes.items()
              if s.get("type") == "http" and s.get("scheme", "").lower() == "bearer"]
    assert bearer, schemes
    ops = operations(spec)
    assert len(ops) >= 18
    for op in ops:
        secured = spec["paths"][op["path"]][op["method"]].get("security", [])
        if op["path"].startswith("/v1/"):
            assert any(bearer[0] in s for s in secured), (op["id"], secured)
        assert op["responses"] or op["id"] in {"get_part_glb", "get_regions_glb",
                                               "get_viewpoint_image", "metrics_endpoint"}, op
    events = next(op for op in ops if op["id"] == "get_plan_events")
    assert events["responses"]["200"].startswith("retry: "), events  # checked as text


def test_docs_html_names_only_local_assets(server: ServerProcess) -> None:
    """The two pages reference scripts, styles and icons of this server only, and those
    are served with their media types."""
    for page in ("/docs", "/redoc"):
        html = httpx.get(server.url + page, timeout=30).text
        assert "cdn." not in html and "fonts.googleapis" not in html, html
        assert "http://" not in html and "https://" not in html, html
    for asset, media in (("swagger-ui/swagger-ui-bundle.js", "javascript"),
                         ("swagger-ui/swagger-ui.css", "text/css"),
                         ("swagger-ui/favicon-32x32.png", "image/png"),
                         ("redoc/redoc.standalone.js", "javascript")):
        r = httpx.get(f"{server.url}/static/docs/{asset}", timeout=30)
        assert r.status_code == 200 and media in r.headers["content-type"], (asset, r.headers)
        assert len(r.content) > 600


def test_swagger_ui_renders_every_operation_offline(
        server: ServerProcess, spec: dict[str, Any],
        watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(server.url + "/docs")
    page.wait_for_selector(".opblock", timeout=30_000)
    ops = operations(spec)
    shown = page.eval_on_selector_all(".opblock", "els => els.map(e => e.id)")
    assert sorted(shown) == sorted(f"operations-{o['tag']}-{o['id']}" for o in ops)
    assert page.locator(".btn.authorize").count() == 1  # the security scheme's button
    screenshot(page, "docs.png")
    for op in ops:
        block = page.locator(f"[id='operations-{op['tag']}-{op['id']}']")
        assert block.locator(".opblock-summary-method").inner_text().lower() == op["method"]
        assert block.locator(".opblock-summary-path").get_attribute("data-path") == op["path"]
        block.locator(".opblock-summary-control").click()
        block.locator(".responses-wrapper").wait_for()
        body = block.locator(".opblock-section-request-body")
        for name, value in op["request"]:
            if name is not None:
                body.locator("select.examples-select-element").select_option(label=name)
            where = f"/docs {op['id']} request example {name}"
            assert shown_json(body.locator(".microlight").first.text_content(), where) == value
        for code, value in op["responses"].items():
            text = block.locator(f"tr.response[data-code='{code}'] .microlight").first
            if isinstance(value, str):
                assert text.text_content() == value, f"/docs {op['id']} {code}"
            else:
                assert shown_json(text.text_content(), f"/docs {op['id']} {code}") == value
        block.locator(".opblock-summary-control").click()
    assert_local_only(watch, server)


def test_redoc_renders_every_operation_offline(
        server: ServerProcess, spec: dict[str, Any],
        watched: tuple[Page, PageWatch]) -> None:
    page, watch = watched
    page.goto(server.url + "/redoc")
    page.wait_for_selector("[data-section-id^='tag/']", timeout=30_000)
    ops = operations(spec)
    screenshot(page, "redoc.png")
    for op in ops:
        section = page.locator(f"[data-section-id='tag/{op['tag']}/operation/{op['id']}']")
        assert section.count() == 1, op["id"]
        head = section.locator(".http-verb").first
        assert head.inner_text().lower() == op["method"]
        assert op["path"] in (section.text_content() or "")
        samples = section.locator("h3:has-text('Request samples') + div")
        panel = samples.locator("[role=tabpanel].react-tabs__tab-panel--selected")
        for ctype, name, value in op["request_media"]:
            choose_type = panel.locator("select.dropdown-select[aria-label='Content type']")
            if choose_type.count():
                choose_type.select_option(ctype)
            if name is not None:
                panel.locator("select.dropdown-select[aria-label='Example']").select_option(
                    label=name)
            where = f"/redoc {op['id']} request {ctype} example {name}"
            if ctype in JSON_TYPES:
                shown = panel.locator(".redoc-json code").text_content()
            else:  # other media types are shown as text (objects as JSON)
                shown = panel.locator("pre").first.text_content()
            if isinstance(value, str):
                assert shown == value, where
            else:
                assert shown_json(shown, where) == value
        samples = section.locator("h3:has-text('Response samples') + div")
        for code, value in op["responses"].items():
            samples.locator(f"[role=tab]:text-is('{code}')").click()
            panel = samples.locator("[role=tabpanel].react-tabs__tab-panel--selected")
            if isinstance(value, str):
                assert panel.locator("pre").first.text_content() == value, (op["id"], code)
            else:
                shown = panel.locator(".redoc-json code")
                assert shown_json(shown.text_content(), f"/redoc {op['id']} {code}") == value
    assert_local_only(watch, server)


def test_swagger_ui_authorize_and_try_it_out(
        server: ServerProcess, watched: tuple[Page, PageWatch]) -> None:
    """Without a key "Try it out" on GET /v1/robots answers 401; after Authorize with the
    key it answers 200 with the robots, and the request carried the Bearer header."""
    page, watch = watched
    page.goto(server.url + "/docs")
    block = page.locator("[id='operations-robots-list_robots']")
    block.wait_for(timeout=30_000)
    block.locator(".opblock-summary-control").click()
    block.locator(".try-out__btn").click()
    status = block.locator(".live-responses-table .response .response-col_status")

    block.locator("button.execute").click()
    status.first.wait_for()
    assert status.first.inner_text().strip() == "401"

    page.locator(".btn.authorize").click()
    dialog = page.locator(".modal-ux")
    dialog.locator("input").first.fill(API_KEY)
    dialog.locator("button.authorize").click()
    assert dialog.locator("button.btn-done").count() == 1
    assert "Authorized" in (dialog.text_content() or "")
    dialog.locator("button.btn-done").click()

    with page.expect_request(lambda r: r.url.endswith("/v1/robots")) as sent:
        block.locator("button.execute").click()
    assert sent.value.headers.get("authorization") == f"Bearer {API_KEY}"
    page.wait_for_function(
        "() => document.querySelector(\"[id='operations-robots-list_robots'] "
        ".live-responses-table .response .response-col_status\")?.innerText.trim() === '200'",
        timeout=30_000)
    body = shown_json(block.locator(".live-responses-table .microlight").first.text_content(),
                      "live response")
    assert "crr" in [r["name"] for r in body["items"]], body
    block.locator(".live-responses-table").scroll_into_view_if_needed()
    screenshot(page, "docs-try-it-out.png")
    # The 401 of the first call is the one console error Chromium logs ("Failed to load
    # resource"): an answer of this server, not a request that left the machine.
    watch.errors = [e for e in watch.errors if "401" not in e]
    assert_local_only(watch, server)
