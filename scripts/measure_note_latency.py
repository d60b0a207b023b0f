#!/usr/bin/env python3
"""The live app's frame-to-note latency: from a frame's arrival to its note's OSC message.

Runs ``python -m app --source synthetic --osc 127.0.0.1:PORT --stats S`` for ``--seconds``, with
a plain UDP listener on PORT that counts the ``/wo/note`` messages, and reads the app's last
``--stats`` line: the median, standard deviation and p90 of the latency the app measured for
each note (app.outputs.Outputs: the time from the frame's arrival from the source, or its due
time for a paced source, to the moment its last message was sent). Prints one table row.

Usage: python scripts/measure_note_latency.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import re
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STATS = re.compile(r"stats: .*?([0-9.]+) fps, .*?frame to note median ([0-9.]+) ms sd ([0-9.]+) "
                   r"p90 ([0-9.]+) over (\d+) notes")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="how long the app plays")
    args = parser.parse_args(argv)
    from app.process import AppExited, AppProcess
    from app.serve import free_port

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.2)
        port = sock.getsockname()[1]
        log = Path(tempfile.mkdtemp(prefix="note-latency-")) / "app.log"
        app = AppProcess(["--source", "synthetic", "--port", free_port(), "--no-local-sound",
                          "--osc", f"127.0.0.1:{port}", "--stats", "5"], log)
        notes = 0
        try:
            try:
                app.url()
            except AppExited as e:
                sys.exit(f"measure_note_latency: error: {e}")
            t0 = time.monotonic()
            while time.monotonic() - t0 < args.seconds + 5.5:      # and one more stats line
                try:
                    notes += sock.recv(4096).startswith(b"/wo/note\0")
                except socket.timeout:
                    pass
        finally:
            app.stop(signal.SIGINT)
    found = STATS.findall(app.log())
    if not found:
        sys.exit(f"measure_note_latency: error: no latency in the app's stats ({log})")
    fps, median, sd, p90, n = found[-1]
    print("| source | fps | notes received over OSC (in the app's last stats) | frame to note, median | sd | p90 |")
    print("| --- | --- | --- | --- | --- | --- |")
    print(f"| synthetic hand, {args.seconds:.0f} s | {float(fps):.1f} | {notes} (the app: {n}) | "
          f"{float(median):.1f} ms | {float(sd):.1f} ms | {float(p90):.1f} ms |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
