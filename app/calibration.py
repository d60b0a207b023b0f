"""Each finger's flexion range and threshold, and the page's calibration flow that sets them.

A finger's flexion (:meth:`app.gestures.GestureRecognizer.raw_flexion`, metres, 0 for the
model's straight finger) is shown on the page's meter on the scale of its :class:`FingerRanges`:
0 at its open level, 1 at its full flexion; the same 0..1 value goes out as MIDI CC and OSC.
The threshold (the rise that fires a note) is drawn on the meter.

Before any calibration every finger spans 0 to ``default_range_m`` with the recognizer's own
threshold. :class:`Calibrator` measures a player's hand in two steps: *open the hand* (each
finger's open level, from ``open_s`` of frames), then *flex each finger once*, in any order,
one at a time (each finger's full flexion; its threshold a share of that range). The result is
kept for the session: every source and tracker after it plays with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.model import FINGERS

from .config import CalibrationConfig, GestureConfig

N = len(FINGERS)


@dataclass(frozen=True)
class FingerRanges:
    """Per finger (thumb .. pinky): open level, full flexion and threshold, in metres.

    ``calibrated`` says which fingers a calibration measured (the others keep the defaults or
    an earlier calibration).
    """

    open_m: tuple[float, ...]
    full_m: tuple[float, ...]
    threshold_m: tuple[float, ...]
    calibrated: tuple[bool, ...] = (False,) * N

    @classmethod
    def default(cls, calibration: CalibrationConfig = CalibrationConfig(),
                gestures: GestureConfig = GestureConfig()) -> "FingerRanges":
        """Before calibrating: 0 to ``default_range_m``, the recognizer's threshold."""
        return cls((0.0,) * N, (calibration.default_range_m,) * N, (gestures.threshold_m,) * N)

    @property
    def span_m(self) -> np.ndarray:
        """(5,) full minus open, at least 1 mm."""
        return np.maximum(np.subtract(self.full_m, self.open_m), 1e-3)

    def levels(self, raw: np.ndarray) -> np.ndarray:
        """(5,) raw flexions (m) on the meters' scale, clipped to 0..1 (NaN stays NaN)."""
        return np.clip((np.asarray(raw, float) - self.open_m) / self.span_m, 0.0, 1.0)

    def threshold_levels(self, sensitivity: float = 1.0) -> np.ndarray:
        """(5,) where each threshold lies on its meter, at ``sensitivity``."""
        return np.clip(np.asarray(self.threshold_m) / max(sensitivity, 1e-3) / self.span_m, 0.0, 1.0)

    def to_json(self) -> dict:
        return {f: {"open_mm": round(1e3 * o, 1), "full_mm": round(1e3 * u, 1),
                    "threshold_mm": round(1e3 * t, 1), "calibrated": bool(c)}
                for f, o, u, t, c in zip(FINGERS, self.open_m, self.full_m, self.threshold_m,
                                         self.calibrated)}


class Calibrator:
    """The two-step calibration, fed one frame at a time.

    Parameters
    ----------
    previous : the ranges so far; fingers not flexed keep theirs.
    config : CalibrationConfig
    """

    def __init__(self, previous: FingerRanges, config: CalibrationConfig = CalibrationConfig()):
        self.previous, self.config = previous, config
        self.step = "open"                       # "open" -> "flex" -> "done"
        self._open: list[np.ndarray] = []
        self._open_t0: float | None = None
        self._flex_t0: float | None = None
        self.open_m = np.zeros(N)
        self.peak_m = np.full(N, -np.inf)
        self.flexed = np.zeros(N, bool)
        self.result: FingerRanges | None = None
        self.timed_out = False

    @property
    def done(self) -> bool:
        return self.step == "done"

    def update(self, t: float, raw: np.ndarray | None) -> None:
        """One frame: the raw flexions (m) of a tracked hand, or None when no hand is seen."""
        if self.done:
            return
        if self.step == "open":
            self._update_open(t, raw)
        else:
            self._update_flex(t, raw)

    def _update_open(self, t: float, raw: np.ndarray | None) -> None:
        if raw is None or not np.all(np.isfinite(raw)):
            self._open, self._open_t0 = [], None         # the open hand must be seen throughout
            return
        if self._open_t0 is None:
            self._open_t0 = t
        self._open.append(np.asarray(raw, float))
        if t - self._open_t0 >= self.config.open_s and len(self._open) >= 3:
            self.open_m = np.percentile(np.stack(self._open), self.config.open_percentile, axis=0)
            self.step, self._flex_t0 = "flex", t

    def _update_flex(self, t: float, raw: np.ndarray | None) -> None:
        c = self.config
        if raw is not None:
            rise = np.where(np.isfinite(raw), np.asarray(raw, float) - self.open_m, -np.inf)
            lead = int(np.argmax(rise))               # one finger at a time: the one rising most
            if not self.flexed[lead]:
                self.peak_m[lead] = max(self.peak_m[lead], raw[lead])
            span = self.peak_m - self.open_m
            back = rise <= 0.5 * span                  # came back half way
            self.flexed |= (span >= c.min_range_m) & back
        if self.flexed.all():
            self._finish()
        elif t - self._flex_t0 >= c.flex_timeout_s:
            self.timed_out = True
            self._finish()

    def _finish(self) -> None:
        c, prev = self.config, self.previous
        lo, hi = c.threshold_range_m
        span = self.peak_m - self.open_m
        thr = np.clip(c.threshold_fraction * span, lo, hi)
        keep = ~self.flexed
        self.result = FingerRanges(
            tuple(np.where(keep, prev.open_m, self.open_m).tolist()),
            tuple(np.where(keep, prev.full_m, self.peak_m).tolist()),
            tuple(np.where(keep, prev.threshold_m, thr).tolist()),
            tuple(bool(x) for x in np.where(keep, prev.calibrated, True)))
        self.step = "done"

    def prompt(self) -> str:
        """What the player is asked to do now, one line."""
        if self.step == "open":
            if self._open_t0 is None:
                return "Calibrating, step 1 of 2: hold your hand open in front of the camera"
            return "Calibrating, step 1 of 2: keep your hand open and still"
        if self.step == "flex":
            todo = [f for f, done in zip(FINGERS, self.flexed) if not done]
            return ("Calibrating, step 2 of 2: flex each finger once, one at a time, all the way "
                    f"(still to flex: {', '.join(todo)})")
        return self.summary()

    def summary(self) -> str:
        """The outcome, one line."""
        if self.result is None:
            return "calibration not finished"
        got = [f for f, ok in zip(FINGERS, self.flexed) if ok]
        missed = [f for f, ok in zip(FINGERS, self.flexed) if not ok]
        text = f"calibrated {', '.join(got)}" if got else "calibrated no finger"
        if missed:
            text += f"; {', '.join(missed)} not flexed in {self.config.flex_timeout_s:g} s, kept as before"
        return text
