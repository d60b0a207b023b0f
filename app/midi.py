"""MIDI out (``--midi``): each note as a note-on and note-off, each finger's flexion as a CC.

Through mido and its python-rtmidi backend: ``--midi`` opens a virtual output port named
"Water Oscillator" that other programs (a synth, a DAW) connect to; ``--midi NAME`` opens an
existing output port instead. Each note is a note-on with the recognizer's velocity (1 to 127)
on the note of its finger (:data:`app.config.NOTE_MIDI`: C5 D5 E5 G5 A5), and a note-off when
the finger re-arms (or the hand is lost); each finger's flexion, from the calibrated range of
the page's meters, goes out as control change ``cc_first + finger`` (20 to 24 by default), 0
to 127, whenever its value changes.

Where no MIDI backend works (no ALSA sequencer, as on a server or in a container),
:func:`open_midi` raises :class:`MidiUnavailable` with one line saying why, and the app plays
on without MIDI. ALSA's own error print-out is silenced so that the line is the only one.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
from typing import Any

import numpy as np

from .config import NOTE_MIDI, MidiConfig
from .outputs import FrameOut

log = logging.getLogger("app")

#: what ``--midi`` without a name opens
VIRTUAL = "virtual"

_ALSA_HANDLER: Any = None       # kept alive: ALSA calls it


class MidiUnavailable(Exception):
    """No MIDI output can be opened; ``str()`` is one line for the user."""


def _quiet_alsa() -> None:
    """Give libasound an error handler that prints nothing (it writes its own lines to stderr
    when there is no sequencer; our one line says it instead)."""
    global _ALSA_HANDLER
    if _ALSA_HANDLER is not None:
        return
    name = ctypes.util.find_library("asound")
    if name is None:
        return
    try:
        lib = ctypes.CDLL(name)
        proto = ctypes.CFUNCTYPE(None, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_int,
                                 ctypes.c_char_p)
        _ALSA_HANDLER = proto(lambda *args: None)
        lib.snd_lib_error_set_handler(_ALSA_HANDLER)
    except (OSError, AttributeError) as e:
        log.debug("cannot silence ALSA's messages: %s", e)


def open_midi(name: str = VIRTUAL, channel: int = 1, config: MidiConfig = MidiConfig(),
              backend: str | None = None) -> "MidiOut":
    """The MIDI output ``--midi`` asks for.

    Parameters
    ----------
    name : ``VIRTUAL`` for a new virtual port named ``config.virtual_name``, else the name of
        an existing output port.
    channel : 1 to 16, as musicians count.
    config : MidiConfig
    backend : a mido backend module (default: ``$MIDO_BACKEND``, else mido's python-rtmidi).

    Raises
    ------
    MidiUnavailable
        No backend, no sequencer, or no such port: one line.
    ValueError
        A channel outside 1 to 16.
    """
    if not 1 <= channel <= 16:
        raise ValueError(f"the MIDI channel must be 1 to 16, got {channel}")
    try:
        import mido
    except ImportError as e:
        raise MidiUnavailable(f"mido is not installed ({e})") from None
    _quiet_alsa()
    be = mido.Backend(backend) if backend else mido.Backend()
    try:
        if name == VIRTUAL:
            port = be.open_output(config.virtual_name, virtual=True)
            where = f"virtual port '{config.virtual_name}'"
        else:
            names = be.get_output_names()
            if name not in names:
                known = ", ".join(repr(n) for n in names) or "none"
                raise MidiUnavailable(f"no MIDI output port named {name!r} (ports: {known})")
            port = be.open_output(name)
            where = f"port '{name}'"
    except MidiUnavailable:
        raise
    except Exception as e:  # noqa: BLE001 - rtmidi's SystemError, ImportError of a backend, ...
        text = " ".join(str(e).split())[:200] or type(e).__name__
        if "ALSA" in text and not os.path.exists("/dev/snd/seq"):
            raise MidiUnavailable("no MIDI output: this machine has no ALSA sequencer (no /dev/snd/seq; "
                                  f"it needs the snd-seq kernel module) (rtmidi: {text})") from None
        raise MidiUnavailable(f"no MIDI output ({text})") from None
    return MidiOut(port, channel, config, f"MIDI {where}, channel {channel}")


class MidiOut:
    """Sends a frame's notes, releases and flexions to a mido output port.

    Parameters
    ----------
    port : a mido output port (anything with ``send(message)`` and ``close()``).
    channel : 1 to 16.
    config : MidiConfig
    name : shown to the user.
    """

    def __init__(self, port: Any, channel: int, config: MidiConfig = MidiConfig(), name: str = "MIDI"):
        import mido

        self._mido, self.port, self.config, self.name = mido, port, config, name
        self.channel = channel - 1                  # mido counts from 0
        self._sounding: set[int] = set()            # fingers whose note-on has had no note-off
        self._cc: list[int | None] = [None] * len(NOTE_MIDI)

    def _msg(self, kind: str, **kw):
        return self._mido.Message(kind, channel=self.channel, **kw)

    def send(self, frame: FrameOut) -> None:
        """Note-offs of the released fingers, note-ons of the notes, then the changed CCs."""
        for i in frame.released:
            self._note_off(i)
        for note in frame.notes:
            if note.index in self._sounding:        # played again before its release
                self._note_off(note.index)
            velocity = int(np.clip(round(note.velocity * 127), 1, 127))   # 0 would be a note-off
            self.port.send(self._msg("note_on", note=NOTE_MIDI[note.index], velocity=velocity))
            self._sounding.add(note.index)
        if not frame.hand_found:
            return
        for i, level in enumerate(frame.levels):
            if not np.isfinite(level):
                continue
            value = int(np.clip(round(level * 127), 0, 127))
            if value != self._cc[i]:
                self._cc[i] = value
                self.port.send(self._msg("control_change", control=self.config.cc_first + i, value=value))

    def _note_off(self, i: int) -> None:
        if i in self._sounding:
            self._sounding.discard(i)
            self.port.send(self._msg("note_off", note=NOTE_MIDI[i], velocity=0))

    def close(self) -> None:
        """Release every sounding note, then close the port."""
        try:
            for i in sorted(self._sounding):
                self._note_off(i)
        finally:
            self.port.close()
