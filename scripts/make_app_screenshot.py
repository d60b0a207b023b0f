#!/usr/bin/env python3
"""Screenshots of the app (``docs/app.png``, ``docs/app_calibration.png``): the synthetic hand,
in headless Chromium.

Starts ``python -m app --source synthetic`` on a free port, opens it with Playwright and the
system's Chromium (:func:`app.browser.find_chromium`; no browser download) and enables sound.
Then it calibrates the fingers: it clicks *Calibrate fingers* and shoots the page during the
second step (``--calibration-out``), once two fingers are done. After the calibration it waits
for a few notes and shoots the page a moment after one (``--out``), while its meter flashes,
its oscillator glows and the water ripples.

Usage: python scripts/make_app_screenshot.py [--out docs/app.png]
       [--calibration-out docs/app_calibration.png] [--notes 4]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "app.png"))
    parser.add_argument("--calibration-out", default=str(ROOT / "docs" / "app_calibration.png"),
                        help="the shot during the calibration ('' for none)")
    parser.add_argument("--notes", type=int, default=4, help="notes to wait for before the shot")
    parser.add_argument("--burst", type=int, default=1, help="several shots, 0.25 s apart (out_K.png)")
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    from app.browser import BrowserNotFound, find_chromium, launch
    from app.process import AppExited, AppProcess
    from app.serve import free_port

    try:
        chromium = find_chromium()
    except BrowserNotFound as e:
        sys.exit(f"make_app_screenshot: error: {e}")

    port = free_port()
    fd, log = tempfile.mkstemp(prefix="app-screenshot-", suffix=".log")
    os.close(fd)
    app = AppProcess(["--source", "synthetic", "--port", port, "--no-local-sound"], log)
    try:
        try:
            url = app.url()
        except AppExited as e:
            sys.exit(f"make_app_screenshot: error: {e}")
        with sync_playwright() as p:
            browser = launch(p, chromium)
            page = browser.new_page(viewport={"width": 1400, "height": 820})
            page.goto(url)
            page.wait_for_selector("#wo-sound-btn", timeout=60_000)
            page.click("#wo-sound-btn")
            for close in page.locator(".mantine-Notification-closeButton").all():
                close.click()                       # the "software WebGL" notice
            seq = lambda: int(page.get_attribute("#wo-feed", "data-seq") or 0)  # noqa: E731
            if args.calibration_out:
                calibrate(page, args.calibration_out)
            start = seq()
            while seq() < start + args.notes:
                time.sleep(0.2)
            page.mouse.move(5, 5)                   # no tooltip in the picture
            flash = page.locator('#wo-meters .wo-meter[data-flash="1"]')
            t0 = time.monotonic()
            while flash.count() == 0 and time.monotonic() - t0 < 60:
                time.sleep(0.02)                    # shoot just after a note, while its meter flashes
            for k in range(args.burst):
                page.screenshot(path=args.out if args.burst == 1 else args.out.replace(".png", f"_{k}.png"))
                time.sleep(0.25)
            browser.close()
    finally:
        app.stop()
    print(f"wrote {args.out}")
    return 0


def calibrate(page, out: str, timeout: float = 180.0) -> None:
    """Calibrate the fingers; shoot ``out`` in the second step once two fingers are done."""
    step = lambda: page.get_attribute("#wo-calibration", "data-step")  # noqa: E731
    page.get_by_role("button", name="Calibrate fingers").click()
    t0 = time.monotonic()
    shot = False
    while time.monotonic() - t0 < timeout:
        if step() == "flex" and not shot and "still to flex" in page.inner_text("#wo-calibration") \
                and page.inner_text("#wo-calibration").split("still to flex: ")[1].count(",") <= 2:
            page.screenshot(path=out)
            print(f"wrote {out}")
            shot = True
        if step() == "" and "calibrated" in page.inner_text("#wo-calibration"):
            return
        time.sleep(0.1)
    sys.exit("make_app_screenshot: error: the calibration did not finish in time")


if __name__ == "__main__":
    sys.exit(main())
