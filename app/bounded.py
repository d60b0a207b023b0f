"""Calls that must not hang the app: run in a daemon thread, given up after a timeout.

Used for what can block for long with no way to cancel it: the depthai device search and
connection, and host-name resolution before serving the page.
"""

from __future__ import annotations

import threading
from typing import Any, Callable


def bounded(fn: Callable[[], Any], timeout: float, what: str, error: type[Exception] = RuntimeError) -> Any:
    """``fn()``'s result, or ``error`` (one line naming ``what``) after ``timeout`` seconds.

    An ``error`` raised by ``fn`` passes as it is; any other exception is turned into
    ``error``, with its type and first 200 characters on one line. A call that times out is left running in its daemon thread: it
    cannot be cancelled, but it no longer holds anything up.
    """
    box: dict = {}

    def target():
        try:
            box["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - reported to the caller below
            box["error"] = e

    th = threading.Thread(target=target, name=what, daemon=True)
    th.start()
    th.join(timeout)
    if th.is_alive():
        raise error(f"{what} did not finish within {timeout:g} s")
    if "error" in box:
        e = box["error"]
        if isinstance(e, error):
            raise e
        raise error(f"{what} failed: {type(e).__name__}: {' '.join(str(e).split())[:200]}")
    return box.get("value")
