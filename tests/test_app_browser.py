"""End to end: ``python -m app --source synthetic`` driven in headless Chromium (Playwright).

Uses Debian's ``chromium`` (``/usr/bin/chromium``, installed by ``scripts/setup.sh test``) with
Playwright's Python package; no browser is downloaded. Set ``APP_SCREENSHOT=path.png`` to keep
the screenshot (``docs/app.png`` is made this way).
"""

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import ROOT

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--autoplay-policy=user-gesture-required"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
    if not CHROMIUM.exists():
        pytest.skip("/usr/bin/chromium is absent (scripts/setup.sh test installs it on Debian)")
    from playwright.sync_api import sync_playwright

    port = free_port()
    log_path = tmp_path / "app.log"
    env = {**os.environ, "PYOPENGL_PLATFORM": "egl", "PYTHONUNBUFFERED": "1"}
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "app", "--source", "synthetic", "--port",
                                 str(port), "--no-local-sound"], cwd=ROOT, env=env, stdout=log,
                                stderr=subprocess.STDOUT)
    try:
        url = wait_until(lambda: (m := re.search(r"open (http://\S+) in a browser",
                                                 log_path.read_text())) and m.group(1),
                         60, "the app to serve", proc)
        assert url == f"http://127.0.0.1:{port}"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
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
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, log_path.read_text()
