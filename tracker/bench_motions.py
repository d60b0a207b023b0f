"""Motions, distances and turns beyond the benchmarks: ``python -m tracker bench motions``.

The six sequences and their variations (:mod:`tracker.bench_variation`) hold no pointing,
pinch or thumb up, no hand nearer than 0.5 or farther than 0.6 m, and no palm turned past
+-40 deg. These cells hold the gestures of :data:`tracker.synth.GESTURES`
(:func:`tracker.synth.gesture_poses`), crossed with hand sizes and sides, finger lengths, wrist
bends, cameras, distances from 0.35 to 1 m, and the palm turning about the hand's long axis up
to +-150 deg (the back of the hand toward the camera). There is no nominal cell to compare
with: the motions are not the paper's. A fresh default :class:`~tracker.pipeline.Tracker` tracks
each cell from frame 0 (:func:`tracker.bench_variation.run_cell`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .model import FINGERS, HandShape, Pose

ORDER_A = ("point", "v", "three", "pinch", "fist", "thumb-up")
ORDER_B = ("v", "fist", "point", "three", "thumb-up", "pinch")
FRAMES = 210


@dataclass(frozen=True)
class MotionCell:
    """Gestures in one order, with one hand, camera, distance and turn."""

    name: str
    gestures: tuple = ORDER_A
    scale: float = 1.0
    hand: str = "right"
    noise: str = "kinect"
    seed: int = 0
    finger_spread: float = 0.0          # finger length factors drawn within +-this
    wrist_deg: tuple | None = None      # (flex, dev) amplitudes of wrist bends
    drift_deg: tuple = (25.0, 25.0, 45.0)
    distance_m: float = 0.55
    turn_deg: float = 0.0

    @property
    def sequence(self) -> str:
        return self.name

    @property
    def label(self) -> str:
        return self.name

    @property
    def kind(self) -> str:
        return "motion"

    @property
    def table(self):
        """The true hand's build: the model's own (bench_variation.Cell.table)."""
        return None

    @property
    def shape(self) -> HandShape:
        k = np.zeros(len(FINGERS))
        if self.finger_spread:
            k = np.random.default_rng(2000 + self.seed).uniform(-self.finger_spread, self.finger_spread,
                                                                len(FINGERS))
        return HandShape(scale=self.scale, hand=self.hand,
                         finger_scale=tuple((f, float(1.0 + x)) for f, x in zip(FINGERS, k)))

    def poses(self, frames: int | None = None) -> list[Pose]:
        from .synth import gesture_poses

        return gesture_poses(self.gestures, frames, self.seed, self.drift_deg, self.distance_m,
                             self.turn_deg, self.wrist_deg)


CELLS = (
    MotionCell("gestures"),
    MotionCell("gestures, left 0.86, fingers +-6 %, tof", scale=0.86, hand="left", noise="tof",
               finger_spread=0.06, seed=1),
    MotionCell("gestures, 1.14, fingers +-6 %, wrist, sr305", scale=1.14, noise="sr305",
               finger_spread=0.06, seed=2, wrist_deg=(30.0, 10.0)),
    MotionCell("gestures B, rx ry +-45, rz +-70", ORDER_B, drift_deg=(45.0, 45.0, 70.0)),
    MotionCell("gestures B, child 0.75 at 0.45 m", ORDER_B, scale=0.75, finger_spread=0.05, seed=3,
               distance_m=0.45),
    MotionCell("gestures B, left at 0.8 m, tof", ORDER_B, hand="left", noise="tof", distance_m=0.8,
               seed=4, finger_spread=0.05),
    MotionCell("gestures B, 1.0 m, tof", ORDER_B, noise="tof", distance_m=1.0, seed=5),
    MotionCell("gestures B, 0.85 at 1.0 m, tof", ORDER_B, noise="tof", distance_m=1.0, seed=6, scale=0.85),
    MotionCell("gestures B, 0.35 m", ORDER_B, distance_m=0.35, seed=7),
    MotionCell("gestures, turn +-60", turn_deg=60.0, drift_deg=(10.0, 10.0, 20.0)),
    MotionCell("gestures, turn +-90, tof, 0.65 m", turn_deg=90.0, drift_deg=(10.0, 10.0, 20.0),
               noise="tof", distance_m=0.65),
    MotionCell("open, turn +-120", ("open",) * 6, turn_deg=120.0, drift_deg=(10.0, 10.0, 20.0)),
    MotionCell("gestures, turn +-150", turn_deg=150.0, drift_deg=(10.0, 10.0, 20.0)),
)


def bench_motions(frames: int | None = None, progress=None) -> dict:
    """Track every cell of :data:`CELLS` (``frames`` each, default :data:`FRAMES`)."""
    from .bench import _machine
    from .bench_variation import run_cells

    frames = frames or FRAMES
    t0 = time.perf_counter()
    rows = [r.row for r in run_cells(CELLS, frames, progress)]
    return {"benchmark": "motions", "frames": frames, "rows": rows,
            "minutes": (time.perf_counter() - t0) / 60.0, "machine": _machine()}


def print_motions(res: dict) -> None:
    def f(x, fmt="{:.2f}"):
        return "-" if x is None else fmt.format(x)

    print(f"motions benchmark: {len(res['rows'])} cells of {res['frames']} frames, a fresh tracker "
          f"from frame 0 (shape estimated, never told), {res['minutes']:.1f} min")
    print(f"  {'cell':<46}{'local':>7}{'found':>7}{'glob<3':>7}{'tips':>7}{'fit':>7}{'scale err':>10}"
          f"{'fingers err med/max':>21}")
    print(f"  {'':<46}{'deg':>7}{'%':>7}{'%':>7}{'%':>7}{'%':>7}{'%':>10}{'%':>21}")
    for r in res["rows"]:
        print(f"  {r['label']:<46}{f(r.get('local_pose_error_deg')):>7}{f(r.get('tracked_pct'), '{:.0f}'):>7}"
              f"{f(r.get('global_within_3deg_pct'), '{:.0f}'):>7}{f(r.get('fingertips_found_pct'), '{:.0f}'):>7}"
              f"{f(r['fit_pct'], '{:.0f}'):>7}{f(r['scale_error_pct'], '{:.1f}'):>10}"
              f"{f(r['finger_error_pct'], '{:.1f}') + ' / ' + f(r['worst_finger_error_pct'], '{:.1f}'):>21}")
    print("  local: mean abs error over the paper's 21 finger angles; found: frames with a hand; "
          "shape errors: median over frames from 1 s on")
