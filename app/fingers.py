"""The fingers' side of a frame: notes, releases, the meters' levels and the calibration.

:class:`FingerPlay` belongs to the playing thread. For each tracked frame it runs the gesture
recognizer (:mod:`app.gestures`), puts each finger's flexion on the meters' 0..1 scale
(:class:`~app.calibration.FingerRanges`), feeds a calibration in progress, and returns a
:class:`~app.outputs.FrameOut` for the outputs (MIDI, OSC) and the page. The ranges and the
sensitivity are the session's: a new tracker (another source, another hand model) gets a new
recognizer with the same ones, and the notes still sounding are released.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .calibration import Calibrator, FingerRanges
from .config import AppConfig
from .gestures import GestureRecognizer, observe
from .outputs import FrameOut

N = 5


class FingerPlay:
    """Recognizer, ranges and calibration of the session.

    Parameters
    ----------
    config : AppConfig
    """

    def __init__(self, config: AppConfig):
        self.config = config
        self.sensitivity = config.gestures.sensitivity
        self.ranges = FingerRanges.default(config.calibration, config.gestures)
        self.recognizer: GestureRecognizer | None = None
        self.calibrator: Calibrator | None = None
        self.last_calibration = ""               # the last calibration's outcome, one line
        self._pending_release: list[int] = []

    # ---- the session's settings
    def use_model(self, model: Any) -> None:
        """A fresh recognizer for a tracker's hand model (None: none until the next model);
        a note still sounding is released with the next frame."""
        if self.recognizer is not None:
            self.recognizer.reset()
            self._pending_release += self.recognizer.released
        self.recognizer = None
        if model is not None:
            self.recognizer = GestureRecognizer(self.config.gestures, model)
            self._apply()

    def _apply(self) -> None:
        rec = self.recognizer
        if rec is not None:
            rec.set_sensitivity(self.sensitivity)
            rec.set_calibration(self.ranges.open_m, self.ranges.threshold_m)

    def set_sensitivity(self, value: float) -> None:
        lo, hi = self.config.gestures.sensitivity_range
        self.sensitivity = float(np.clip(value, lo, hi))
        self._apply()

    @property
    def threshold_levels(self) -> np.ndarray:
        """(5,) each finger's threshold on its meter at the current sensitivity."""
        return self.ranges.threshold_levels(self.sensitivity)

    # ---- calibration
    def start_calibration(self) -> None:
        """Begin the two-step calibration (open hand, then each finger); notes are silent
        until it ends."""
        self.calibrator = Calibrator(self.ranges, self.config.calibration)

    def cancel_calibration(self) -> None:
        if self.calibrator is not None:
            self.calibrator = None
            self.last_calibration = "calibration cancelled; the ranges are as before"

    @property
    def calibrating(self) -> bool:
        return self.calibrator is not None

    def prompt(self) -> str:
        """What the page asks the player, or the last calibration's outcome."""
        return self.calibrator.prompt() if self.calibrator is not None else self.last_calibration

    # ---- per frame
    def update(self, t: float, state: Any, arrived: float | None = None) -> FrameOut:
        """One tracked frame (a tracker ``HandState``) -> what the outputs and the page need.

        Raises what the recognizer raises (the caller then takes a fresh one, :meth:`use_model`).
        """
        rec = self.recognizer
        arrived = time.perf_counter() if arrived is None else arrived
        obs = observe(t, state, self.config.gestures.tip_source)
        notes = rec.update(obs) if rec is not None else []
        released = sorted(set(self._pending_release) | set(rec.released if rec is not None else []))
        self._pending_release = []
        found = obs is not None
        raw = rec.raw if found and rec is not None else None
        levels = self.ranges.levels(raw) if raw is not None else np.full(N, np.nan)
        fit = getattr(state, "fit", None)
        fit_ok = bool(found and (fit.ok if fit is not None else True))
        if self.calibrator is not None:
            notes = []                              # the calibration's flexions play nothing
            self.calibrator.update(t, raw)
            if self.calibrator.done:
                self.ranges = self.calibrator.result
                self.last_calibration = self.calibrator.summary()
                self.calibrator = None
                self._apply()
                if rec is not None:
                    rec.reset()                     # flexions measured anew from the open levels
                    released = sorted(set(released) | set(rec.released))
                levels = self.ranges.levels(raw) if raw is not None else levels
        return FrameOut(t, arrived, found, fit_ok, levels, notes, released)
