"""What the instrument sends to other programs each frame (MIDI, OSC), and how late.

The playing thread hands every frame's result to :class:`Outputs` as a :class:`FrameOut`:
the notes fired, the fingers released (re-armed), each finger's flexion on the meters' 0..1
scale, and whether a hand is found and fits. Each output (:class:`app.midi.MidiOut`,
:class:`app.osc.OscOut`) sends what it needs of it. A failing output is a one-line message
(repeats counted by :class:`~app.messages.MessageLog`) and never stops the instrument.

The latency of each note, from its frame's arrival from the source to the moment its last
message was sent, is kept (:meth:`Outputs.latency_ms`): the live frame-to-note latency.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from .gestures import Note
from .messages import one_line


@dataclass
class FrameOut:
    """One frame's result, for the outputs.

    Attributes
    ----------
    t : the frame's time on the source's clock (s).
    arrived : ``time.perf_counter()`` when the source delivered the frame.
    hand_found : a hand is tracked in this frame.
    fit_ok : and its fitted model explains the depth (``HandState.fit.ok``).
    levels : (5,) each finger's flexion, 0 (open) .. 1 (fully flexed, as calibrated); NaN
        where unknown.
    notes : the notes fired in this frame.
    released : the fingers (0 thumb .. 4 pinky) whose note ends in this frame.
    """

    t: float
    arrived: float
    hand_found: bool
    fit_ok: bool
    levels: np.ndarray
    notes: list[Note] = field(default_factory=list)
    released: list[int] = field(default_factory=list)


class Output(Protocol):
    """An output: ``name`` (shown to the user), ``send(frame)`` and ``close()``."""

    name: str

    def send(self, frame: FrameOut) -> None: ...

    def close(self) -> None: ...


class Outputs:
    """Every output the user asked for, and the notes' latency.

    Parameters
    ----------
    outputs : the opened outputs.
    report : report(level, one-line text), for failures.
    kept : how many notes' latencies are kept.
    """

    def __init__(self, outputs: list[Output] | None = None,
                 report: Callable[[str, str], None] | None = None, kept: int = 500):
        self.outputs = list(outputs or [])
        self._report = report or (lambda level, text: None)
        self._latency: deque[float] = deque(maxlen=kept)
        self.sent = 0                  # frames sent, to every output

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.outputs]

    def send(self, frame: FrameOut) -> None:
        """Send ``frame`` to every output; note each note's latency."""
        for out in self.outputs:
            try:
                out.send(frame)
            except Exception as e:  # noqa: BLE001 - a listener gone must not stop the instrument
                self._report("warning", f"sending to {out.name} failed: {one_line(e)}")
        self.sent += 1
        if frame.notes:
            self._latency.extend([(time.perf_counter() - frame.arrived) * 1e3] * len(frame.notes))

    def latency_ms(self) -> dict | None:
        """Median, standard deviation, p90 and count of the kept notes' frame-to-note latency
        (ms), or None before the first note."""
        if not self._latency:
            return None
        d = np.asarray(self._latency)
        return {"median": float(np.median(d)), "sd": float(np.std(d)),
                "p90": float(np.percentile(d, 90)), "notes": int(d.size)}

    def close(self) -> None:
        for out in self.outputs:
            try:
                out.close()
            except Exception as e:  # noqa: BLE001 - closing must not raise
                self._report("warning", f"closing {out.name} failed: {one_line(e)}")
        self.outputs = []
