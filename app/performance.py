"""Scripted performances of a virtual hand: timed finger flexions and whole-hand moves.

A :class:`Performance` turns a list of :class:`FlexEvent` (a finger curls by ``amount`` in
``duration`` seconds, holds, and extends again) and :class:`HandMove` (the whole hand shifts
and turns, fingers still) into a hand pose at any time. It drives the synthetic source (a
looping melody), the bundled demo recording and the gesture benchmark, whose ground truth is
the list of events that should fire a note.

``amount`` is the share of the synthetic sequences' natural flexion (``tracker.synth``): 0.5 is
about 41 degrees at the MCP and 49 at the PIP joint.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tracker.model import FINGERS, Pose, clip_to_limits
from tracker.synth import _flexed, _min_jerk

#: neighbours of each finger that follow a flexion a little (tendons are shared)
_NEIGHBOURS = {"thumb": (), "index": ("middle",), "middle": ("index", "ring"),
               "ring": ("middle", "pinky"), "pinky": ("ring",)}


@dataclass(frozen=True)
class FlexEvent:
    """One flexion of one finger.

    Attributes
    ----------
    t : start of the flexion (s).
    finger : one of ``FINGERS``.
    amount : 0..1, share of a full natural flexion.
    duration : time to curl (s); a sudden flexion takes 0.15 to 0.25 s.
    hold : time held bent (s).
    release : time to extend again (s).
    fires : whether it should play a note (slow flexions should not).
    """

    t: float
    finger: str
    amount: float = 0.55
    duration: float = 0.2
    hold: float = 0.25
    release: float = 0.35
    fires: bool = True

    @property
    def end(self) -> float:
        return self.t + self.duration + self.hold + self.release

    @property
    def peak_speed_t(self) -> float:
        """When the flexion is fastest: half way through the curl (a minimum-jerk curve's
        speed peaks at its midpoint)."""
        return self.t + self.duration / 2

    def envelope(self, t: np.ndarray) -> np.ndarray:
        """0 (open) .. 1 (bent by ``amount``) at times ``t``."""
        up = _min_jerk((t - self.t) / self.duration)
        down = _min_jerk((t - self.t - self.duration - self.hold) / self.release)
        return up - down


@dataclass(frozen=True)
class HandMove:
    """The whole hand moves out by ``shift`` (m) and ``turn_deg`` (rx, ry, rz) and back."""

    t: float
    duration: float
    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turn_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def envelope(self, t: np.ndarray) -> np.ndarray:
        half = self.duration / 2
        return _min_jerk((t - self.t) / half) - _min_jerk((t - self.t - half) / half)


@dataclass
class Performance:
    """A timed performance of one hand.

    Parameters
    ----------
    events, moves : what happens, in any order.
    duration : length (s); a looping source wraps around it, so the hand's drift is periodic.
    palm_center : the hand's resting palm centre (m, camera frame).
    drift : amplitude of the slow drift of the palm (m) and of its rotation (deg).
    neighbour_share : share of a flexion that the neighbouring fingers follow.
    seed : phases of the drift.
    """

    events: list[FlexEvent]
    duration: float
    moves: list[HandMove] = field(default_factory=list)
    palm_center: tuple[float, float, float] = (0.0, -0.01, -0.55)
    drift_m: tuple[float, float, float] = (0.012, 0.010, 0.015)
    drift_deg: tuple[float, float, float] = (3.0, 3.0, 5.0)
    neighbour_share: float = 0.12
    rest_amount: float = 0.06
    name: str = "performance"
    seed: int = 0

    def __post_init__(self):
        for e in self.events:
            if e.finger not in FINGERS:
                raise ValueError(f"unknown finger {e.finger!r}")
        rng = np.random.default_rng(self.seed)
        self._phases = rng.uniform(0, 2 * np.pi, (3, 6))
        self._rest = _flexed(FINGERS, self.rest_amount)
        self._flex = {f: _flexed([f], 1.0) for f in FINGERS}

    @property
    def expected(self) -> list[FlexEvent]:
        """The events that should each play one note, in time order."""
        return sorted((e for e in self.events if e.fires), key=lambda e: e.t)

    def _drift(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 6) periodic drift of the palm (m) and rotation (rad)."""
        amp = np.concatenate([self.drift_m, np.radians(self.drift_deg)])
        out = np.zeros((len(t), 6))
        for k in range(1, 4):
            out += np.sin(2 * np.pi * k * t[:, None] / self.duration + self._phases[k - 1]) / 3
        return out * amp

    def poses_at(self, t: np.ndarray) -> list[Pose]:
        """The hand's poses at times ``t`` (s)."""
        t = np.atleast_1d(np.asarray(t, float))
        angles = np.repeat(self._rest[None], len(t), axis=0)
        for e in self.events:
            env = e.envelope(t)[:, None] * e.amount
            angles += env * self._flex[e.finger]
            for g in _NEIGHBOURS[e.finger]:
                angles += env * self.neighbour_share * self._flex[g]
        angles = clip_to_limits(angles)
        glob = self._drift(t)
        glob[:, :3] += np.asarray(self.palm_center)
        for m in self.moves:
            env = m.envelope(t)[:, None]
            glob += env * np.concatenate([m.shift, np.radians(m.turn_deg)])
        return [Pose(g[:3], g[3:], a) for g, a in zip(glob, angles)]

    def pose_at(self, t: float) -> Pose:
        return self.poses_at(np.array([t]))[0]

    def poses(self, fps: float = 30.0) -> list[Pose]:
        """Every frame of the performance at ``fps``."""
        return self.poses_at(np.arange(int(round(self.duration * fps))) / fps)


# --------------------------------------------------------------------------- the repertoire

def melody(seed: int = 0) -> Performance:
    """A short looping tune (about 9 s) on the five fingers, for the synthetic source and demo."""
    # (start s, finger, amount, flexing time s): a rising and falling pentatonic phrase, a
    # quick pair, and a pause before the loop starts again
    tune = [(0.6, "thumb", 0.75, 0.20), (1.4, "index", 0.55, 0.18), (2.2, "middle", 0.55, 0.20),
            (3.0, "ring", 0.55, 0.20), (3.8, "pinky", 0.6, 0.18), (4.8, "ring", 0.5, 0.22),
            (5.5, "middle", 0.55, 0.18), (6.3, "index", 0.6, 0.20), (6.65, "middle", 0.55, 0.20),
            (7.6, "thumb", 0.75, 0.22)]
    events = [FlexEvent(t, f, a, d) for t, f, a, d in tune]
    return Performance(events, duration=9.0, name="melody", seed=seed)


def benchmark_performances(seed: int = 6) -> list[Performance]:
    """The gesture benchmark's scripted performances, with their expected notes.

    ``single``: each finger flexes suddenly, four times, with varied depth and speed.
    ``pairs``: two fingers in quick succession (0.25 to 0.35 s apart).
    ``still``: slow flexions and fast whole-hand moves that must play nothing.
    """
    rng = np.random.default_rng(seed)
    order = ["index", "ring", "thumb", "middle", "pinky"] * 4
    rng.shuffle(order)
    single, t = [], 0.6
    for f in order:
        amount = rng.uniform(0.75, 0.95) if f == "thumb" else rng.uniform(0.45, 0.65)
        single.append(FlexEvent(t, f, amount, rng.uniform(0.15, 0.25), hold=rng.uniform(0.15, 0.3)))
        t += rng.uniform(0.95, 1.15)
    single_perf = Performance(single, duration=t + 0.5, name="single", seed=seed + 1)

    pairs_list = [("index", "middle"), ("middle", "ring"), ("ring", "pinky"), ("thumb", "index"),
                  ("pinky", "index"), ("middle", "thumb"), ("ring", "index"), ("index", "pinky")]
    pairs, t = [], 0.6
    for a, b in pairs_list:
        gap = rng.uniform(0.25, 0.35)
        for k, f in enumerate((a, b)):
            amount = rng.uniform(0.75, 0.95) if f == "thumb" else rng.uniform(0.45, 0.6)
            pairs.append(FlexEvent(t + k * gap, f, amount, rng.uniform(0.15, 0.22), hold=0.2,
                                   release=0.3))
        t += gap + 1.25
    pairs_perf = Performance(pairs, duration=t + 0.3, name="pairs", seed=seed + 2)

    still, moves, t = [], [], 0.6
    for f in ("index", "middle", "ring", "pinky", "thumb", "middle", "index", "ring"):
        dur = rng.uniform(1.1, 1.6)
        amount = rng.uniform(0.8, 1.0) if f == "thumb" else rng.uniform(0.5, 0.7)
        still.append(FlexEvent(t, f, amount, dur, hold=0.3, release=dur, fires=False))
        t += 2 * dur + 0.6
    for shift, turn in (((0.08, 0.0, 0.0), (0, 0, 0)), ((0.0, 0.06, 0.05), (0, 0, 0)),
                        ((0.0, 0.0, 0.0), (0, 0, 30)), ((0.03, 0.0, 0.0), (12, 12, 0))):
        moves.append(HandMove(t, 0.7, shift, turn))
        t += 1.3
    still_perf = Performance(still, duration=t + 0.3, moves=moves, name="still", seed=seed + 3)
    return [single_perf, pairs_perf, still_perf]

