"""Finding a Chromium for the headless-browser tools (end-to-end test, screenshot, soak).

Nothing is downloaded: the browser is the system's own. ``$CHROMIUM`` names it explicitly;
otherwise the usual install paths of Debian (``chromium``), Ubuntu (``chromium-browser``, or the
snap), and Google Chrome are tried, then the same names on ``$PATH``. Playwright's Python
package drives it (``executable_path``), headless, without a GPU.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Mapping

#: where distributions install it, in the order tried
CHROMIUM_PATHS = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/snap/bin/chromium",
                  "/usr/bin/google-chrome", "/usr/bin/google-chrome-stable")
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: headless on a server: no sandbox (containers, root), software WebGL, nothing fetched
CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync")
#: set (to anything but "" or "0") where the browser test must run: it then fails, not skips,
#: when no browser is found (``.ci/run`` sets it)
REQUIRE_ENV = "APP_BROWSER_TEST_REQUIRED"


class BrowserNotFound(Exception):
    """No usable Chromium; ``str()`` says where it looked and how to get one."""


def _executable(path: Path) -> bool:
    return path.is_file() and os.access(path, os.X_OK)


def find_chromium(env: Mapping[str, str] | None = None, paths: tuple[str, ...] = CHROMIUM_PATHS) -> Path:
    """The Chromium executable to drive.

    Parameters
    ----------
    env : the environment (default ``os.environ``); ``CHROMIUM`` there wins.
    paths : install paths tried before ``$PATH``.

    Raises
    ------
    BrowserNotFound
        When ``$CHROMIUM`` is set but not an executable file, or nothing is found.
    """
    env = os.environ if env is None else env
    given = env.get("CHROMIUM", "")
    if given:
        p = Path(given)
        if not _executable(p):
            raise BrowserNotFound(f"CHROMIUM={given}: not an executable file")
        return p
    for candidate in paths:
        if _executable(Path(candidate)):
            return Path(candidate)
    for name in CHROMIUM_NAMES:
        found = shutil.which(name, path=env.get("PATH"))
        if found:
            return Path(found)
    raise BrowserNotFound(f"no Chromium found (tried {', '.join(paths)} and "
                          f"{', '.join(CHROMIUM_NAMES)} on PATH); install Debian's chromium "
                          "(scripts/setup.sh test does) or set CHROMIUM=/path/to/chromium")


def browser_required(env: Mapping[str, str] | None = None) -> bool:
    """Whether the caller demands the browser test run (``$APP_BROWSER_TEST_REQUIRED``)."""
    env = os.environ if env is None else env
    return env.get(REQUIRE_ENV, "") not in ("", "0")


def launch(playwright, executable: Path | None = None):
    """A headless Chromium browser from a ``sync_playwright()`` handle."""
    return playwright.chromium.launch(executable_path=str(executable or find_chromium()),
                                      args=list(CHROMIUM_ARGS))
