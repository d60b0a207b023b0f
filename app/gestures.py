"""The instrument's five gestures: a sudden flexion of one finger plays that finger's note.

Each frame, every fingertip is expressed in the hand's own frame (palm centre and rotation of
the fitted pose), so moving or turning the whole hand moves nothing there. A finger's flexion
coordinate ``s`` is its fingertip's position along the direction the tip travels when the finger
curls (from the hand model), 0 when straight. A note fires when ``s`` rose by
``threshold / sensitivity`` within ``window_s``, fast enough, while the other fingertips stayed
still (a grasp is not a note). The finger then stays silent until it has come back part of the
way (re-armed on extension). The note's velocity comes from the closing speed. Guards against
tracking errors are described in :class:`GestureRecognizer`.

Fingertips come from the tracker's :class:`HandState`: the detected tip when there is one,
else the fitted model's tip (a strongly curled finger's tip is not detected, but the model's
follows it). Run ``python -m app.gestures bench`` for the benchmark on the real tracker.
"""

from __future__ import annotations

import sys
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracker.model import FINGERS, HandModel, Pose, euler_to_matrix, rotation_angle

from .config import GestureConfig

#: the rules a note may fire by (``GestureConfig.fire_on``; :meth:`GestureRecognizer._strikes`)
FIRE_RULES = ("distance", "speed", "peak")


@dataclass(frozen=True)
class Note:
    """One recognized gesture.

    Attributes
    ----------
    finger : str
        One of ``tracker.model.FINGERS``.
    index : int
        Its position in FINGERS (0 thumb .. 4 pinky), which is also the note's index.
    t : float
        Time of the frame that fired it (s, the source's clock).
    velocity : float
        Loudness 0..1, from the closing speed.
    displacement : float
        How far the tip moved toward the palm within the window (m).
    """

    finger: str
    index: int
    t: float
    velocity: float
    displacement: float

    def to_json(self) -> dict:
        return {"finger": self.finger, "index": self.index, "t": round(self.t, 4),
                "velocity": round(self.velocity, 3), "displacement_m": round(self.displacement, 4)}


@dataclass
class Observation:
    """What the recognizer needs of one frame: the hand frame and the five fingertips.

    Attributes
    ----------
    t : float
        Frame time (s).
    palm_center : (3,) array, metres, camera frame.
    rotation : (3, 3) array, hand-to-camera rotation.
    tips : (5, 3) array of fingertips in the camera frame, FINGERS order; NaN rows are missing.
    detected : (5, 3) the detected fingertips alone (NaN where none), optional.
    pose : the fitted pose, optional; with ``detected`` it tells whether a tip sits on another
        finger (possibly mislabelled).
    """

    t: float
    palm_center: np.ndarray
    rotation: np.ndarray
    tips: np.ndarray
    detected: np.ndarray | None = None
    pose: Pose | None = None


def observe(t: float, state: Any, tip_source: str = "auto") -> Observation | None:
    """An :class:`Observation` of a tracker ``HandState`` (None when no hand was found).

    ``tip_source``: ``"auto"`` takes each detected fingertip and the fitted model's tip where
    none was detected, ``"model"`` only the model's, ``"detected"`` only the detected ones.
    """
    if not getattr(state, "hand_found", False) or getattr(state, "pose", None) is None:
        return None
    pose: Pose = state.pose
    detected = getattr(state, "fingertips", None) or {}
    model = getattr(state, "model_fingertips", None) or {}
    tips = np.full((len(FINGERS), 3), np.nan)
    seen = np.full((len(FINGERS), 3), np.nan)
    for i, f in enumerate(FINGERS):
        d, m = detected.get(f), model.get(f)
        if d is not None:
            seen[i] = np.asarray(d, float).reshape(3)
        if tip_source == "model":
            p = m
        elif tip_source == "detected":
            p = d
        else:
            p = d if d is not None else m
        if p is not None:
            tips[i] = np.asarray(p, float).reshape(3)
    return Observation(float(t), np.asarray(pose.palm_center, float),
                       euler_to_matrix(*pose.rotation), tips, seen, pose)


def flexion_directions(model: HandModel | None = None, amount: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The direction in which each fingertip moves as it curls, and its straight position.

    Measured on ``model`` (a right hand by default; a left hand's are mirrored) between the open
    hand and a natural flexion of ``amount`` (0 open .. 1 curled) of that finger alone.

    Returns
    -------
    directions : (5, 3) unit vectors in the hand frame.
    straight : (5,) the flexion coordinate of each straight finger (m).
    """
    from tracker.synth import _flexed  # the natural flexion of the synthetic sequences

    model = model or HandModel()
    rest = Pose(palm_center=np.zeros(3))
    open_tips = model.forward(rest).fingertips
    out = np.empty((len(FINGERS), 3))
    for i, f in enumerate(FINGERS):
        bent = model.forward(Pose(np.zeros(3), np.zeros(3), _flexed([f], amount))).fingertips[i]
        d = bent - open_tips[i]
        out[i] = d / np.linalg.norm(d)
    return out, np.einsum("ij,ij->i", open_tips, out)


@dataclass
class _Finger:
    """Per-finger state: the flexion trajectory and whether the finger may fire."""

    history: deque = field(default_factory=deque)   # (t, s, local tip (3,))
    armed: bool = True
    fired_t: float = -np.inf
    base: float = 0.0     # s before the flexion that fired
    peak: float = 0.0     # largest s since it fired


def _median3(x: np.ndarray) -> np.ndarray:
    """Running median of 3 along axis 0 (ends kept): removes one-frame spikes."""
    if len(x) < 3:
        return x
    out = x.copy()
    out[1:-1] = np.median(np.stack([x[:-2], x[1:-1], x[2:]]), axis=0)
    return out


class GestureRecognizer:
    """Per-finger sudden-flexion detector with re-arming and velocity.

    Parameters
    ----------
    config : GestureConfig
    model : HandModel, optional
        The tracked hand (its side and size give the flexion directions).

    Notes
    -----
    Tracking is not perfect, and five guards keep its errors from playing notes:

    - a flexion must start from an extended finger (``start_open_m`` from straight): the
      tracking of a bent finger jitters, and it is re-armed only by extending it anyway;
    - one-frame spikes: the window's starting level is taken from the median-of-3 filtered
      trajectory, and the frame before the firing one must already be part of the way up
      (``confirm_fraction`` of the threshold), so a single wrong frame neither lowers the start
      nor fires;
    - a wrong hand frame moves every fingertip at once, and a fast flexion drags its neighbours'
      tracking along: a note needs the other fingertips to stay within ``others_floor_m`` (or
      ``others_ratio`` of the firing displacement) in 3D over the window;
    - a fingertip within ``min_tip_separation_m`` of another finger (its detected tip, or the
      fitted model's last joints and tip) may be that finger's, mislabelled (a curled finger's
      knuckle often is): it plays nothing;
    - a palm that jumps faster than ``max_palm_speed_mps`` is a tracking failure, and one that
      turns faster than ``max_palm_turn_dps`` drags the fingers' tracking along: no notes for
      ``palm_holdoff_s``.

    Examples
    --------
    >>> rec = GestureRecognizer()
    >>> notes = rec.update(observe(t, tracker.update(depth)))   # doctest: +SKIP
    """

    def __init__(self, config: GestureConfig = GestureConfig(), model: HandModel | None = None):
        if config.fire_on not in FIRE_RULES:
            raise ValueError(f"fire_on must be one of {', '.join(FIRE_RULES)}, got {config.fire_on!r}")
        self.config = config
        self.sensitivity = config.sensitivity
        self.model = model or HandModel()
        self.directions, self.straight = flexion_directions(self.model)
        #: each finger's open level (m, added to the model's straight finger) and threshold
        #: at sensitivity 1 (m): the model's and config's until :meth:`set_calibration`
        self.open_m = np.zeros(len(FINGERS))
        self.base_threshold_m = np.full(len(FINGERS), config.threshold_m)
        self.released: list[int] = []
        self.reset()

    @property
    def threshold_m(self) -> np.ndarray:
        """(5,) the displacement that fires each finger's note at the current sensitivity."""
        return self.base_threshold_m / max(self.sensitivity, 1e-3)

    def set_sensitivity(self, value: float) -> None:
        lo, hi = self.config.sensitivity_range
        self.sensitivity = float(np.clip(value, lo, hi))

    def set_calibration(self, open_m, threshold_m) -> None:
        """Each finger's open level and threshold (m, at sensitivity 1), from a player's
        calibration (:mod:`app.calibration`): flexions are measured from the open level."""
        open_m, threshold_m = np.asarray(open_m, float), np.asarray(threshold_m, float)
        if open_m.shape != (len(FINGERS),) or threshold_m.shape != (len(FINGERS),) \
                or not np.all(np.isfinite(open_m)) or not np.all(threshold_m > 0):
            raise ValueError("a calibration needs five finite open levels and five positive thresholds")
        self.open_m, self.base_threshold_m = open_m.copy(), threshold_m.copy()

    def reset(self) -> None:
        """Forget every trajectory (the hand was lost); all fingers re-armed (a finger that
        had played is in :attr:`released`)."""
        fingers = getattr(self, "fingers", [])
        self.released = sorted(set(self.released) | {i for i, f in enumerate(fingers) if not f.armed})
        self.fingers = [_Finger() for _ in FINGERS]
        self._last: Observation | None = None
        self._quiet_until = -np.inf
        self._intervals: deque = deque(maxlen=15)

    @property
    def window_s(self) -> float:
        """The window: ``window_s``, or ``min_window_frames`` frames at a low frame rate."""
        if not self._intervals:
            return self.config.window_s
        return max(self.config.window_s, self.config.min_window_frames * float(np.median(self._intervals)))

    def local_tips(self, obs: Observation) -> np.ndarray:
        """(5, 3) fingertips in the hand frame (palm centre origin); NaN rows where missing."""
        local = (obs.tips - obs.palm_center) @ obs.rotation        # camera -> hand frame
        far = np.linalg.norm(local, axis=1) > self.config.max_tip_distance_m
        local[far] = np.nan
        return local

    def raw_flexion(self, obs: Observation) -> np.ndarray:
        """(5,) flexion of each finger from the model's straight finger (m), whatever the
        calibration; NaN where a tip is missing."""
        return np.einsum("ij,ij->i", self.local_tips(obs), self.directions) - self.straight

    def flexion(self, obs: Observation) -> np.ndarray:
        """(5,) flexion ``s`` (m) of each finger: 0 at its open level (straight, or as
        calibrated), about 0.1 when bent by 45 degrees; NaN where a tip is missing."""
        return self.raw_flexion(obs) - self.open_m

    def _palm_jumped(self, obs: Observation) -> bool:
        prev = self._last
        if prev is None:
            return False
        dt = obs.t - prev.t
        speed = np.linalg.norm(obs.palm_center - prev.palm_center) / dt
        turn = np.degrees(rotation_angle(prev.rotation.T @ obs.rotation)) / dt
        return bool(speed > self.config.max_palm_speed_mps or turn > self.config.max_palm_turn_dps)

    def _window(self, f: _Finger, t: float):
        """The window's samples: times, s, filtered s, local tips and filtered local tips."""
        cut = t - self.window_s - 1e-9
        pts = [h for h in f.history if h[0] >= cut]
        ts = np.array([h[0] for h in pts])
        ss = np.array([h[1] for h in pts])
        ps = np.array([h[2] for h in pts]).reshape(-1, 3)
        return ts, ss, _median3(ss), ps, _median3(ps)

    def update(self, obs: Observation | None) -> list[Note]:
        """Feed one frame (None: no hand); returns the notes it fires (usually none)."""
        c = self.config
        self.released = []
        if obs is None:
            self.reset()
            return []
        t = obs.t
        if self._last is not None and not (0 < t - self._last.t <= c.max_gap_s):
            self.reset()
        if self._palm_jumped(obs):
            self._quiet_until = t + c.palm_holdoff_s
        if self._last is not None:
            self._intervals.append(t - self._last.t)
        self._last = obs
        local = self.local_tips(obs)
        s = np.einsum("ij,ij->i", local, self.directions) - self.straight - self.open_m
        self.raw = s + self.open_m               # the meters' input (app.calibration)
        n = len(FINGERS)
        rise, prev_rise, speed, moved = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        now_speed, last_speed = np.zeros(n), np.zeros(n)
        for i, f in enumerate(self.fingers):
            if np.isfinite(s[i]):
                f.history.append((t, float(s[i]), local[i].copy()))
            while f.history and f.history[0][0] < t - c.history_s:
                f.history.popleft()
            if self._rearm(f, s[i], t):
                self.released.append(i)
            if not np.isfinite(s[i]):
                continue
            ts, ss, sf, ps, pf = self._window(f, t)
            if len(ts) < 2:
                continue
            j = int(np.argmin(sf))
            base = min(sf[j], ss[-1])
            rise[i], prev_rise[i] = ss[-1] - base, ss[-2] - base
            # the fastest closing between two frames since the window's lowest point
            if j < len(ts) - 1:
                v = np.diff(sf[j:]) / np.maximum(np.diff(ts[j:]), 1e-3)
                speed[i], now_speed[i] = float(np.max(v)), float(v[-1])
                last_speed[i] = float(v[-2]) if len(v) > 1 else 0.0
            moved[i] = float(np.max(np.linalg.norm(pf - local[i], axis=1)))
        self.diagnostics = {"t": t, "s": s, "rise": rise, "prev_rise": prev_rise, "moved": moved,
                            "speed": speed, "now_speed": now_speed,
                            "armed": [f.armed for f in self.fingers], "quiet": t < self._quiet_until}
        if t < self._quiet_until:
            return []
        notes = []
        thr_all = self.threshold_m
        # a calibrated hand that flexes less also flexes slower: speeds scale with its threshold
        pace_all = self.base_threshold_m / c.threshold_m
        for i, f in enumerate(self.fingers):
            thr, pace = thr_all[i], pace_all[i]
            if not f.armed or t - f.fired_t < c.refractory_s:
                continue
            if not self._strikes(rise[i], prev_rise[i], now_speed[i], last_speed[i], thr, pace):
                continue
            if s[i] - rise[i] > c.start_open_m:
                continue          # not from an extended finger: a bent one's tracking jitter
            if self._ambiguous(obs, i):
                continue          # its tip is where another finger's is: maybe mislabelled
            others = np.delete(moved, i)
            if others.max() > max(c.others_floor_m, c.others_ratio * rise[i]):
                continue          # several fingertips moving together: a grasp or a bad frame
            if speed[i] < c.min_speed_mps * pace:
                continue          # a slow flexion (seen through a long, low-frame-rate window)
            velocity = float(np.clip(speed[i] / (c.velocity_full_mps * pace), c.velocity_min, 1.0))
            notes.append(Note(FINGERS[i], i, t, velocity, float(rise[i])))
            f.armed, f.fired_t = False, t
            f.base, f.peak = float(s[i] - rise[i]), float(s[i])
        return notes

    def _ambiguous(self, obs: Observation, i: int) -> bool:
        """Whether finger ``i``'s tip lies within ``min_tip_separation_m`` of another finger:
        its detected tip, or the fitted model's last two joints and tip."""
        points = []
        if obs.detected is not None:
            points.append(np.delete(obs.detected, i, axis=0))
        if obs.pose is not None:
            joints = self.model.forward(obs.pose).joints[1:].reshape(len(FINGERS), 4, 3)
            points.append(np.delete(joints[:, 1:], i, axis=0).reshape(-1, 3))
        if not points:
            return False
        d = np.linalg.norm(np.vstack(points) - obs.tips[i], axis=1)
        return bool(np.nanmin(d, initial=np.inf) < self.config.min_tip_separation_m)

    def _strikes(self, rise: float, prev_rise: float, now_speed: float, last_speed: float,
                 thr: float, pace: float = 1.0) -> bool:
        """Whether a finger's flexion fires now, by the rule ``config.fire_on``.

        ``distance``: it rose by the threshold (and the frame before was already
        ``confirm_fraction`` of the way). ``speed``: it rose by ``strike_fraction`` of the
        threshold and closes at ``strike_speed_mps`` (divided by the sensitivity, as the
        threshold is, and scaled by ``pace``, the calibrated threshold's share of the default)
        or faster now. ``peak``: it rose by
        ``strike_fraction`` of the threshold and its closing speed has just passed its peak
        (it slows down: the moment of the strike). The later two also fire on the distance.
        """
        c = self.config
        if prev_rise < c.confirm_fraction * thr * (c.strike_fraction if c.fire_on != "distance" else 1.0):
            return False
        if rise >= thr:
            return True
        if c.fire_on == "distance" or rise < c.strike_fraction * thr:
            return False
        if c.fire_on == "speed":
            return now_speed >= c.strike_speed_mps * pace / max(self.sensitivity, 1e-3)
        return last_speed >= c.min_speed_mps * pace and now_speed < last_speed

    def _rearm(self, f: _Finger, s: float, t: float) -> bool:
        """Re-arm a finger that played once it has come back (or after a timeout); True when
        it is re-armed now (its note is released)."""
        if f.armed:
            return False
        if np.isfinite(s):
            f.peak = max(f.peak, s)
            if s <= f.peak - self.config.rearm_fraction * (f.peak - f.base):
                f.armed = True
        if t - f.fired_t > self.config.rearm_timeout_s:
            f.armed = True
        return f.armed


if __name__ == "__main__":   # python -m app.gestures bench ...
    from app.gestures_bench import main

    sys.exit(main())
