"""The operator console in headless Chromium against a real server on the twin."""

from __future__ import annotations

import shutil
from contextlib import contextmanager

import pytest

from tests.api.conftest import FINAL_STATES as FINAL, LONG_PLAN_TOML, TOKEN, coil_deenergised, twin_devices, wait_for_state, wait_until

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
SWEEP_TOML = """
name = "console-sweep"
[defaults]
duty = 0.8
force_mN = 6.8
cycles = 30
settle_s = 0.3
rest_s = 0.1
[grid]
period_ms = [25.0, 35.0]
"""

pytestmark = pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="Debian's chromium package is not installed")


@contextmanager
def console_page(base_url: str, height: int = 900):
    """Headless Chromium on the console at ``base_url``: console errors kept in
    ``page.problems``, requests beyond the server refused and kept in ``page.outside``."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": height})
        page.problems = []
        page.outside = []
        page.on("console", lambda message: message.type == "error" and page.problems.append(message.text))
        page.on("pageerror", lambda error: page.problems.append(str(error)))
        page.route("**/*", lambda route: _local_only(route, base_url, page.outside))
        page.goto(base_url + "/")
        try:
            yield page
        finally:
            browser.close()


@pytest.fixture
def page(twin_server):
    with console_page(twin_server.url) as page:
        yield page


def _local_only(route, base_url: str, outside: list[str]) -> None:
    """Let requests to the server through; record and refuse any other (the lab has no internet)."""
    if route.request.url.startswith(base_url) or route.request.url.startswith("data:") or route.request.url.startswith("blob:"):
        route.continue_()
    else:
        outside.append(route.request.url)
        route.abort()


def _submit(page, tmp_path, name: str, text: str) -> str:
    plan = tmp_path / name
    plan.write_text(text)
    page.fill("#token", TOKEN)
    page.dispatch_event("#token", "change")
    page.set_input_files("#plan-file", str(plan))
    with page.expect_response(lambda r: r.url.endswith("/campaigns") and r.request.method == "POST") as reply:
        page.click("#submit-plan")
    assert reply.value.status == 202, reply.value.text()
    return reply.value.json()["id"]


def _shows_the_comparison(page, campaign_id: str) -> None:
    """The verdict of GET /campaigns/{id}/comparison and, per setting, the model band, the model
    as measured and the measured mean with its interval on the plot."""
    page.wait_for_function(f"document.getElementById('campaign-name').textContent.includes('{campaign_id}')")
    page.wait_for_function("/(agrees|disagrees) with the model: χ²\\/dof = [0-9.e+-]+ over 2 setting/"
                           ".test(document.getElementById('verdict').textContent)", timeout=60_000)
    assert page.get_attribute("#verdict", "data-agree") in ("true", "false")
    for selector in ("#model-band rect", "#comparison .as-measured", "#comparison .mean", "#comparison line"):
        assert page.locator(selector).count() == 2, selector


def test_console_runs_a_campaign_plots_it_and_its_stop_button_deenergises(page, twin_server, tmp_path):
    page.wait_for_function("document.getElementById('rig-state').dataset.state === 'idle'")
    assert page.inner_text("#backend") == "sim"

    campaign_id = _submit(page, tmp_path, "sweep.toml", SWEEP_TOML)
    page.wait_for_function(f"document.getElementById('campaign-name').textContent.includes('{campaign_id}')")
    page.wait_for_function("document.querySelectorAll('#measured circle').length === 2", timeout=90_000)
    page.wait_for_function("(document.getElementById('model-curve').getAttribute('d') || '').length > 20")
    page.wait_for_function("document.getElementById('campaign-state').dataset.state === 'completed'", timeout=90_000)
    assert page.inner_text("#progress-text") == "2 / 2 trials"
    page.wait_for_function("document.getElementById('frame').naturalWidth > 0")
    assert page.get_attribute("#report-link", "hidden") is None
    _shows_the_comparison(page, campaign_id)
    with twin_server.client() as client:
        assert wait_for_state(client, campaign_id, FINAL)["state"] == "completed"

    board, supply = twin_devices(twin_server.service)
    long_id = _submit(page, tmp_path, "long.toml", LONG_PLAN_TOML)
    wait_until(lambda: supply.state.output_on and board.output_runs() and board.output_runs()[-1].t_stop_s is None, 30)
    page.click("#stop")
    page.wait_for_selector("#stop.done")
    assert coil_deenergised(board, supply)
    with twin_server.client() as client:
        assert wait_for_state(client, long_id, FINAL)["state"] == "aborted"
    page.wait_for_function("document.getElementById('supply-output').textContent === 'off'", timeout=10_000)
    page.wait_for_function("parseFloat(document.getElementById('supply-age').textContent) < 5", timeout=10_000)
    page.select_option("#campaign-select", campaign_id)
    _shows_the_comparison(page, campaign_id)
    page.screenshot(path=str(tmp_path / "console.png"))
    assert page.problems == [] and page.outside == []


def test_api_docs_render_offline(page, twin_server):
    page.goto(twin_server.url + "/docs")
    page.wait_for_selector(".opblock", timeout=30_000)
    summaries = page.locator(".opblock-summary-path").all_inner_texts()
    assert any("/rig/stop" in text for text in summaries) and any("/campaigns" in text for text in summaries)
    assert page.locator(".btn.authorize").count() == 1
    assert page.problems == [] and page.outside == []
