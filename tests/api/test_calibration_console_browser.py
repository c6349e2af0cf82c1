"""The coil calibration page in headless Chromium: a real server, the simulated balance and KA3005P
on ptys, the test as the operator's hands (the simulated coil) and clicks (the page's buttons)."""

from __future__ import annotations

import re
import shutil

import pytest

from rig.api.service import RigService
from sim_bench.devices.coil_on_balance import SimulatedCoilCalibrationBench
from tests.api.conftest import TOKEN, serve
from tests.api.test_coil_acquisition import hands
from tests.api.test_console_browser import CHROMIUM, console_page
from tests.calibration.test_acquire import TWIN_MOMENT

pytestmark = pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="Debian's chromium package is not installed")

STATE = "document.getElementById('acq-state').dataset.state"
SHOWS_A_NEW_PROMPT = ("(last) => !document.getElementById('prompt-box').hidden && "
                      "document.getElementById('confirm').dataset.prompt !== last || "
                      f"['fitting', 'completed', 'cancelled', 'failed'].includes({STATE})")


@pytest.fixture
def page(data_dir):
    live = serve(RigService("sim", data_dir))
    with console_page(live.url, height=1000) as page:
        page.click("text=coil calibration")
        page.wait_for_url("**/console/calibration")
        yield page
    live.stop()


@pytest.mark.slow
def test_the_page_runs_the_acquisition_confirming_each_prompt_and_shows_the_fit(page, tmp_path):
    assert page.inner_text("#acq-state") == "no acquisition"
    page.fill("#token", TOKEN)
    page.dispatch_event("#token", "change")
    with SimulatedCoilCalibrationBench(settling_s=0.01, seed=7) as bench:
        page.fill("#positions", "2:29:9")
        page.fill("#currents", "0.5")
        page.fill("#balance-url", bench.balance_path)
        page.fill("#supply-url", bench.supply_path)
        page.fill("#magnet-position", "32")
        with page.expect_response(lambda r: "/acquisitions/coil" in r.url and r.request.method == "POST") as reply:
            page.click("#start")
        assert reply.value.status == 202, reply.value.text()

        confirmed = []
        while True:
            page.wait_for_function(SHOWS_A_NEW_PROMPT, arg=confirmed[-1] if confirmed else "", timeout=60_000)
            if page.evaluate(STATE) not in ("running", "waiting"):
                break
            page.wait_for_function("document.getElementById('reading').textContent !== '–'")
            hands(bench.setup, page.inner_text("#prompt-text"))
            confirmed.append(page.get_attribute("#confirm", "data-prompt"))
            with page.expect_response(lambda r: r.url.endswith("/confirm")) as reply:
                page.click("#confirm")
            assert reply.value.status == 200, reply.value.text()

        page.wait_for_function(f"{STATE} === 'completed'", timeout=60_000)
        assert not bench.supply.state.output_on
        assert len(confirmed) == 8
        assert page.inner_text("#acq-progress-text") == "17 / 17 rows written"
        low, high = map(float, re.search(r"^coil_moment = .* A m\^2 +\(95 %: ([\d.]+) … ([\d.]+)\)",
                                         page.inner_text("#fit-headline")).groups())
        assert (low + high) / 2 == pytest.approx(TWIN_MOMENT, rel=1e-4), (low, high)
        assert "coil_axial_offset" in page.inner_text("#fit-estimates")
        page.wait_for_function("document.getElementById('fit-plot').naturalWidth > 0")
        assert float(page.inner_text("#reading")) == pytest.approx(25.31, abs=0.01)
        page.screenshot(path=str(tmp_path / "calibration.png"), full_page=True)

        with page.expect_response(lambda r: "/acquisitions/coil" in r.url and r.request.method == "POST") as reply:
            page.click("#start")
        second = reply.value.json()["id"]
        page.wait_for_function(f"{STATE} === 'waiting' && document.getElementById('acq-line').textContent.startsWith('{second}')")
        assert page.inner_text("#fit-headline") == "–" and page.get_attribute("#fit-plot", "src") is None
        with page.expect_response(lambda r: r.url.endswith("/cancel")) as reply:
            page.click("#cancel")
        assert reply.value.status == 200, reply.value.text()
        page.wait_for_function(f"{STATE} === 'cancelled'")
        assert "cancelled by the operator at: move the coil to 2 mm" in page.inner_text("#acq-error")
    assert page.problems == [] and page.outside == []
