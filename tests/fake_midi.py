"""A mido backend for the tests (``MIDO_BACKEND=tests.fake_midi``), for machines without an ALSA
sequencer: output ports, virtual ones included, that other programs' input ports can connect to
by name, as on a sequencer; one existing port, "Synth 1". With ``$FAKE_MIDI_LOG`` set, every
message sent is also appended to that file as a JSON line (``{"port", "bytes", "wall"}``), so a
test can read what an app in another process sent.
"""

from __future__ import annotations

import json
import os
import time

from mido.ports import BaseInput, BaseOutput

#: ports that exist before the app starts (a synth's)
EXISTING = ["Synth 1"]
#: open virtual output ports, and the input ports connected to each port name
VIRTUAL: set[str] = set()
CONNECTED: dict[str, list["Input"]] = {}


def get_devices(**kwargs) -> list[dict]:
    names = EXISTING + sorted(VIRTUAL)
    return [{"name": n, "is_input": n in VIRTUAL, "is_output": n in EXISTING} for n in names]


class Output(BaseOutput):
    def _open(self, virtual: bool = False, **kwargs) -> None:
        if virtual:
            VIRTUAL.add(self.name)
        elif self.name not in EXISTING:
            raise OSError(f"unknown port {self.name!r}")

    def _send(self, msg) -> None:
        for port in CONNECTED.get(self.name, []):
            port._messages.append(msg)
        path = os.environ.get("FAKE_MIDI_LOG")
        if path:
            with open(path, "a") as f:
                f.write(json.dumps({"port": self.name, "bytes": msg.bytes(), "wall": time.time()}) + "\n")

    def _close(self) -> None:
        VIRTUAL.discard(self.name)


class Input(BaseInput):
    """An input connected to the output port of the same name (another program reading it)."""

    def _open(self, **kwargs) -> None:
        CONNECTED.setdefault(self.name, []).append(self)

    def _close(self) -> None:
        CONNECTED[self.name].remove(self)
