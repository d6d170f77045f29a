"""The live view page in headless Chromium: it loads, draws the frame with its stixels, lists services."""

from __future__ import annotations

import pytest

from tests.conftest import wait_for
from tests.gateway import feed
from tests.gateway.browser import chromium_driver, close_driver
from tests.gateway.processes import start_gateway

pytestmark = pytest.mark.integration


def canvas_pixel(driver, x: int, y: int) -> list[int]:
    return driver.execute_script(
        "return Array.from(document.getElementById('canvas').getContext('2d').getImageData(arguments[0], arguments[1], 1, 1).data);",
        x, y)


def test_page_draws_stixels_coloured_by_distance_and_lists_services(router, procs, tmp_path):
    url = start_gateway(procs, router, tmp_path / "state")
    procs.start("echo", "-m", "tests.common.echo_service", "--connect", router)
    procs.start("feed", "-m", "tests.gateway.feed", "--connect", router, "--rate", "5")
    driver = chromium_driver()
    try:
        driver.get(url + "/")
        assert driver.title == "lostcargo live view"
        state = lambda: driver.execute_script("return window.lostcargo")  # noqa: E731
        wait_for(lambda: state()["framesDrawn"] > 0 and state()["stixelsDrawn"] > 0, timeout=20,
                 what="a frame drawn with stixels")
        wait_for(lambda: {"echo", "gateway"} <= set(state().get("services") or []), timeout=10,
                 what="status table rows")
        rows = driver.execute_script(
            "return Array.from(document.querySelectorAll('#status-table tbody tr')).map(r => r.dataset.service)")
        assert {"echo", "gateway"} <= set(rows)
        w, h = driver.execute_script("const c = document.getElementById('canvas'); return [c.width, c.height]")
        assert (w, h) == (feed.WIDTH, feed.HEIGHT)

        # inside each stixel the grey image is tinted: near (8 m) red, far (80 m) green; outside stays grey
        (u0, w0, t0, b0, _), (u1, w1, t1, b1, _), (u2, w2, t2, b2, _) = feed.STIXELS
        near = canvas_pixel(driver, u0 + w0 // 2, (t0 + b0) // 2)
        far = canvas_pixel(driver, u2 + w2 // 2, (t2 + b2) // 2)
        outside = canvas_pixel(driver, 300, 40)
        assert near[0] > near[1] + 60, near
        assert far[1] > far[0] + 60, far
        assert max(abs(c - feed.GREY) for c in outside[:3]) < 10, outside
        assert driver.execute_script("return window.lostcargo.errors.length") == 0
        driver.save_screenshot(str(tmp_path / "liveview.png"))
    finally:
        close_driver(driver)
