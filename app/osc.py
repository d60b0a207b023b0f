"""OSC out (``--osc HOST:PORT``): notes, flexions and the hand, as UDP messages (python-osc).

The addresses (documented in the README):

- ``/wo/note`` *finger* (string), *note index* (int, 0 thumb .. 4 pinky), *velocity* (float,
  0..1): on each note;
- ``/wo/flex`` five floats 0..1, thumb to pinky: every frame with a hand, each finger's flexion
  on the calibrated range of the page's meters (0 open, 1 fully flexed);
- ``/wo/hand`` *found* (int 0/1), *fit ok* (int 0/1): every frame.

The host is resolved once, within a bounded time, so that no message waits on a name lookup.
"""

from __future__ import annotations

import socket

import numpy as np

from tracker.model import FINGERS

from .bounded import bounded
from .outputs import FrameOut


def parse_target(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for an IPv6 address) -> (host, port); ValueError, one line."""
    host, sep, port = str(text).rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--osc must be HOST:PORT with a port 1..65535, got {text!r}")
    return host, int(port)


def resolve(host: str, port: int, timeout: float = 3.0) -> tuple[int, str]:
    """(address family, numeric address) of ``host``, within ``timeout`` s; ValueError if none."""
    def lookup():
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except socket.gaierror as e:
            raise ValueError(f"--osc {host}:{port}: not a known host name or address ({e.strerror})") from None
        return infos[0][0], infos[0][4][0]

    return bounded(lookup, timeout, f"looking up {host} for --osc", ValueError)


class OscOut:
    """Sends each frame to an OSC receiver over UDP.

    Parameters
    ----------
    host, port : the receiver.
    timeout : seconds allowed to resolve ``host``.
    """

    def __init__(self, host: str, port: int, timeout: float = 3.0):
        from pythonosc.udp_client import SimpleUDPClient

        family, address = resolve(host, port, timeout)
        self.client = SimpleUDPClient(address, port, family=family)
        self.name = f"OSC {host}:{port}"

    def send(self, frame: FrameOut) -> None:
        """``/wo/note`` per note, ``/wo/flex`` with a hand, ``/wo/hand`` always."""
        c = self.client
        for note in frame.notes:
            c.send_message("/wo/note", [FINGERS[note.index], int(note.index), float(note.velocity)])
        if frame.hand_found:
            levels = np.nan_to_num(np.clip(frame.levels, 0.0, 1.0), nan=0.0)
            c.send_message("/wo/flex", [float(x) for x in levels])
        c.send_message("/wo/hand", [int(bool(frame.hand_found)), int(bool(frame.fit_ok))])

    def close(self) -> None:
        self.client.close()
