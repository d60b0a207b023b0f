"""End to end: ``python -m app --source synthetic`` driven in headless Chromium (Playwright).

Uses the system's Chromium (:func:`app.browser.find_chromium`: ``$CHROMIUM``, else Debian's
``chromium``, Ubuntu's ``chromium-browser`` or snap, Google Chrome; ``scripts/setup.sh test``
installs Debian's) with Playwright's Python package; no browser is downloaded. Without a browser
the test skips, unless ``$APP_BROWSER_TEST_REQUIRED`` is set (``.ci/run`` sets it): then it
fails. Set ``APP_SCREENSHOT=path.png`` to keep the screenshot.
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.browser import CHROMIUM_ARGS, BrowserNotFound, browser_required, find_chromium
from app.process import AppProcess
from app.serve import free_port

from .conftest import ROOT

#: as a user's browser: audio only after a click (the sound button's)
TEST_ARGS = [*CHROMIUM_ARGS, "--autoplay-policy=user-gesture-required"]


def chromium_or_skip() -> Path:
    """The browser to drive; without one the test skips, or fails where it is required."""
    try:
        path = find_chromium()
        import playwright.sync_api  # noqa: F401 - the driver, from the test extras
    except (BrowserNotFound, ImportError) as e:
        if browser_required():
            pytest.fail(f"the browser test is required here but cannot run: {e}")
        pytest.skip(str(e))
    return path


def wait_until(cond, timeout: float, what: str, proc=None):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = cond()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the app exited while waiting for {what}")
        time.sleep(0.2)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


def int_attr(page, selector: str, name: str) -> int:
    value = page.get_attribute(selector, name)
    return int(value) if value not in (None, "") else -1


@pytest.mark.slow
def test_app_plays_in_the_browser(tmp_path):
    chromium = chromium_or_skip()
    from playwright.sync_api import sync_playwright

    port = free_port()
    app = AppProcess(["--source", "synthetic", "--port", port, "--no-local-sound"], tmp_path / "app.log")
    proc, log_path = app.proc, app.log_path
    try:
        url = app.url(60)
        assert url == f"http://127.0.0.1:{port}"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(chromium), args=TEST_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 850})
            page.goto(url)
            page.wait_for_selector("#wo-sound-btn", timeout=60_000)
            page.click("#wo-sound-btn")
            assert page.get_attribute("#wo-sound-btn", "data-state") == "on"
            # a second tab comes and goes; it must not disturb the first
            other = browser.new_page()
            other.goto(url)
            other.wait_for_selector("#wo-feed", timeout=60_000)
            # the synthetic hand plays: notes appear in the log and this tab plays them
            wait_until(lambda: int_attr(page, "#wo-sound-btn", "data-played") >= 1
                       and page.locator("#wo-feed .wo-note").count() >= 2, 150,
                       "notes in the log, played in the browser", proc)
            fingers = page.locator("#wo-feed .wo-note").evaluate_all(
                "els => els.map(e => e.dataset.finger)")
            assert set(fingers) <= {"thumb", "index", "middle", "ring", "pinky"}
            other.close()
            check_meters_status_and_calibration(page, log_path, proc)
            # change a control: sound off; the server acts (feed and log say so) ...
            page.get_by_label("Sound", exact=True).uncheck()
            wait_until(lambda: page.get_attribute("#wo-feed", "data-sound") == "0", 20,
                       "the server to turn sound off", proc)
            wait_until(lambda: "app: sound off" in log_path.read_text(), 10, "the log line", proc)
            played = int_attr(page, "#wo-sound-btn", "data-played")
            seq = int_attr(page, "#wo-feed", "data-seq")
            # ... and the next note is logged, still after the other tab closed, but not played
            wait_until(lambda: int_attr(page, "#wo-feed", "data-seq") > seq, 120,
                       "a note after sound off", proc)
            time.sleep(0.3)
            assert int_attr(page, "#wo-sound-btn", "data-played") == played
            shot = Path(os.environ.get("APP_SCREENSHOT") or tmp_path / "app.png")
            page.screenshot(path=str(shot))
            assert shot.stat().st_size > 20_000
            browser.close()
        status = log_path.read_text()
        assert "Traceback" not in status and "error" not in status.lower().replace("error_", "")
    finally:
        app.stop(signal.SIGTERM, timeout=20)
    assert proc.returncode == 0, app.log()


def meters(page) -> list[dict]:
    return page.locator("#wo-meters .wo-meter").evaluate_all("els => els.map(e => ({...e.dataset}))")


def check_meters_status_and_calibration(page, log_path: Path, proc) -> None:
    """The five meters with their thresholds, a flash on a note; the tracker's fit and the hand
    length in the status; Recalibrate reaching the tracker; the calibration flow to its end."""
    m = meters(page)
    assert [x["finger"] for x in m] == ["thumb", "index", "middle", "ring", "pinky"]
    assert all(x["threshold"] == "0.400" and x["calibrated"] == "0" for x in m)   # 40 mm of 100
    seen = set()

    def flashed():
        for x in meters(page):
            if x["flash"] == "1":
                seen.add(x["finger"])
        return seen
    wait_until(flashed, 90, "a meter's flash on a note", proc)
    wait_until(lambda: any(x["level"] and float(x["level"]) > 0.4 for x in meters(page)), 60,
               "a flexion past its threshold on a meter", proc)
    status = page.inner_text("body")
    assert re.search(r"fit ok|fit off: (data to model [0-9.]+ mm, model to data [0-9]+ %|[0-9]+ % of the hand unexplained)", status), status
    assert re.search(r"hand length \d{3} mm \((estimating|estimated|the model's; not estimated yet)\)", status)
    page.get_by_role("button", name="Recalibrate").click()
    wait_until(lambda: "estimating the hand's size anew" in page.inner_text("body"), 20,
               "the tracker to recalibrate", proc)
    page.get_by_role("button", name="Calibrate fingers").click()
    wait_until(lambda: page.get_attribute("#wo-calibration", "data-step") == "open", 20,
               "the calibration's first step", proc)
    assert "hold your hand open" in page.inner_text("#wo-calibration") or \
        "keep your hand open" in page.inner_text("#wo-calibration")
    wait_until(lambda: page.get_attribute("#wo-calibration", "data-step") == "flex", 60,
               "the calibration's second step", proc)
    wait_until(lambda: page.get_attribute("#wo-calibration", "data-step") == "", 150,
               "the calibration to finish", proc)
    assert page.inner_text("#wo-calibration").startswith("calibrated thumb, index, middle, ring, pinky")
    assert all(x["calibrated"] == "1" for x in meters(page))
    assert "app: calibrating the fingers" in log_path.read_text()


# --------------------------------------------------------------------------- finding the browser

def fake_browser(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n")
    path.chmod(0o755)
    return path


def test_chromium_is_found_by_variable_path_or_name(tmp_path):
    mine = fake_browser(tmp_path / "opt" / "my-chromium")
    assert find_chromium({"CHROMIUM": str(mine), "PATH": ""}) == mine
    with pytest.raises(BrowserNotFound, match=r"CHROMIUM=.*nope: not an executable file"):
        find_chromium({"CHROMIUM": str(tmp_path / "nope"), "PATH": ""})
    snap = fake_browser(tmp_path / "snap" / "bin" / "chromium")
    assert find_chromium({"PATH": ""}, paths=(str(tmp_path / "none"), str(snap))) == snap
    ubuntu = fake_browser(tmp_path / "bin" / "chromium-browser")        # Ubuntu's name, on PATH
    assert find_chromium({"PATH": str(tmp_path / "bin")}, paths=()) == ubuntu
    with pytest.raises(BrowserNotFound, match="no Chromium found .* set CHROMIUM="):
        find_chromium({"PATH": str(tmp_path / "empty")}, paths=(str(tmp_path / "none"),))


def _run_browser_test(env_extra: dict) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "APP_BROWSER_TEST_REQUIRED"}
    env.update({"CHROMIUM": "/nonexistent/chromium", **env_extra})
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "tests/test_app_browser.py", "-k", "test_app_plays_in_the_browser"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)


def test_without_a_browser_the_end_to_end_test_skips_but_fails_where_required():
    skipped = _run_browser_test({})
    assert skipped.returncode == 0 and "1 skipped" in skipped.stdout, skipped.stdout
    failed = _run_browser_test({"APP_BROWSER_TEST_REQUIRED": "1"})
    assert failed.returncode == 1 and "1 failed" in failed.stdout, failed.stdout
    assert "required here but cannot run: CHROMIUM=/nonexistent/chromium" in failed.stdout


def test_ci_requires_the_browser_test():
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert "export APP_BROWSER_TEST_REQUIRED=1" in lines
    assert lines.index("export APP_BROWSER_TEST_REQUIRED=1") < lines.index("exec ./test.sh")
