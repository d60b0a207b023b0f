"""What the app tells its user: one-line messages, kept for the page and written to the log.

Every failure of the playing thread or the recorder is a :class:`Message`: the page shows the
newest (:mod:`app.ui`), and each is a log line on stderr. The same text again right after is
not a new message but a repeat count, and is logged only its first 3 times and every 100th:
a source failing on every frame fills neither the page nor the log.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

log = logging.getLogger("app")
LEVELS = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


@dataclass(frozen=True)
class Message:
    """One thing the user must see."""

    t: float            # time.time() of its last occurrence
    level: str          # "info" | "warning" | "error"
    text: str           # one line
    count: int = 1      # how many times in a row it happened

    def line(self) -> str:
        return self.text if self.count == 1 else f"{self.text} (x{self.count})"


def one_line(e: BaseException) -> str:
    """An exception as one short line: its message, with its type unless it is the app's own."""
    text = " ".join(str(e).split())[:300]
    own = type(e).__module__.split(".")[0] in ("app", "tracker")
    return text if own and text else f"{type(e).__name__}: {text}"


class MessageLog:
    """Thread-safe, bounded list of the newest messages; ``report`` also logs.

    Parameters
    ----------
    kept : how many messages are kept.
    """

    def __init__(self, kept: int = 50):
        self._items: deque[Message] = deque(maxlen=kept)
        self._lock = threading.Lock()
        self.seq = 0                    # grows with every report: the page refreshes on change

    def report(self, level: str, text: str) -> None:
        """Record (and log) ``text``, one line, at ``level`` ("info", "warning" or "error")."""
        text = " ".join(str(text).split())
        with self._lock:
            last = self._items[-1] if self._items else None
            if last is not None and last.text == text and last.level == level:
                msg = Message(time.time(), level, text, last.count + 1)
                self._items[-1] = msg
            else:
                msg = Message(time.time(), level, text)
                self._items.append(msg)
            self.seq += 1
        if msg.count <= 3 or msg.count % 100 == 0:
            log.log(LEVELS.get(level, logging.WARNING), "%s", msg.line())

    def recent(self, n: int | None = None) -> list[Message]:
        """The newest ``n`` messages (all kept when None), oldest first."""
        with self._lock:
            items = list(self._items)
        return items if n is None else items[-n:]
