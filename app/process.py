"""The app as a child process: started with a log file, its page address read from the log,
its memory read from ``/proc``, and stopped by a signal as a user would (Ctrl-C or ``kill``).

Used by the soak (:mod:`app.soak`), the screenshot script and the end-to-end tests.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
URL_RE = re.compile(r"open (http://\S+) in a browser")


def rss_mb(pid: int | str = "self") -> float:
    """Resident memory (MB) of process ``pid`` (this one by default), from ``/proc`` (Linux);
    elsewhere this process's peak, from ``resource``."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        if pid != "self":
            raise
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class AppExited(Exception):
    """The app ended before it was asked to; ``str()`` holds the end of its log."""


class AppProcess:
    """``python -m app ARGS`` in the repository, stdout and stderr into ``log_path``.

    Parameters
    ----------
    args : the app's command-line arguments.
    log_path : file receiving everything the app prints.
    env : extra environment variables.
    prelude : Python code run in the app's process before it starts (tests patch a device
        search with it).
    """

    def __init__(self, args: list[str], log_path: str | os.PathLike, env: dict | None = None,
                 prelude: str = ""):
        self.log_path = Path(log_path)
        full_env = {**os.environ, "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "egl"),
                    "PYTHONUNBUFFERED": "1", **(env or {})}
        cmd = [sys.executable, "-m", "app"] if not prelude else \
            [sys.executable, "-c", f"{prelude}\nimport sys\nfrom app.__main__ import main\nsys.exit(main(sys.argv[1:]))"]
        with open(self.log_path, "w") as log:
            self.proc = subprocess.Popen([*cmd, *map(str, args)], cwd=ROOT,
                                         env=full_env, stdout=log, stderr=subprocess.STDOUT)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_for(self, pattern: str | re.Pattern, timeout: float, what: str) -> re.Match:
        """The first match of ``pattern`` in the log, waiting up to ``timeout`` seconds.

        Raises
        ------
        AppExited
            If the app ends first.
        TimeoutError
            If nothing matched in time.
        """
        rx = re.compile(pattern) if isinstance(pattern, str) else pattern
        t0 = time.monotonic()
        while True:
            m = rx.search(self.log())
            if m:
                return m
            if self.proc.poll() is not None:
                raise AppExited(f"the app exited ({self.proc.returncode}) while waiting for {what}: "
                                f"{self.log()[-2000:]}")
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
            time.sleep(0.1)

    def url(self, timeout: float = 90.0) -> str:
        """The page's address, once the app serves it."""
        return self.wait_for(URL_RE, timeout, "the app to serve its page").group(1)

    def rss_mb(self) -> float:
        """The app's resident memory (MB), from ``/proc`` (Linux)."""
        return rss_mb(self.pid)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
        """Send ``sig`` and wait for the exit status; killed if it takes over ``timeout`` s."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode

    def __enter__(self) -> "AppProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
