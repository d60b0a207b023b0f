"""Compile the tracker's inner loops (tracker.kernels) ahead of its first use.

numba compiles each loop the first time it is called and keeps the machine code in
``tracker/__pycache__``; without that cache the first frame a tracker sees takes about 15 s
on a 2-core machine. ``scripts/setup.sh`` runs this module once after installing (and again
when ``tracker/kernels.py`` changes), so that the app's and the tests' first frames are quick:
it tracks a few rendered frames of both hands, which calls every loop with the array types
the tracker uses.

    python -m tracker.warmup

Compiled or not, each loop is then loaded from that cache the first time a process runs it,
0.2 to 0.4 s in all. :func:`load_kernels` does it when a tracker is made, so that a camera's
first picture is not held up by it (nor a recording's frame rate).
"""

from __future__ import annotations

import time

import cv2
import numpy as np


def warm(frames: int = 3) -> float:
    """Track ``frames`` rendered frames of the synthetic grasp with each hand; the seconds
    taken."""
    from .camera import Intrinsics
    from .model import HandModel, HandShape
    from .pipeline import Tracker
    from .render import Renderer
    from .synth import BACKGROUND_MM, sequence_poses

    t0 = time.perf_counter()
    K = Intrinsics.kinect_qvga()
    poses = sequence_poses("grasp")[:frames]
    for hand in ("right", "left"):
        with Renderer(K, HandModel(HandShape(hand=hand)), background_mm=BACKGROUND_MM) as r:
            depths = [r.render(p, with_points=False).depth_mm for p in poses]
        with Tracker(K, hand=hand) as tr:
            for i, d in enumerate(depths):
                tr.update(d, i / 30)
    return time.perf_counter() - t0


def load_kernels(tracker) -> None:
    """Run the model's kinematics, the refinement (its energy and Jacobian), the per-finger
    search, the shape's normal equations and the fit once, on an open hand rendered 0.5 m in
    front of ``tracker``'s camera (a :class:`tracker.pipeline.Tracker`). The tracker's state is
    left as it was: its pose, its shape's estimate and its detector are not touched, and the
    stages keep nothing of the frame."""
    from .fit import region_points
    from .model import ANGLE_NAMES, LABELS, Pose
    from .refine import FrameData

    K, cfg = tracker.K, tracker.config
    pose = Pose(np.array([0.0, 0.0, -0.5]), np.zeros(3), np.zeros(len(ANGLE_NAMES)))
    r = tracker.parser.renderer.render(pose, with_points=False)
    depth, labels = r.depth_mm, r.labels
    if depth.shape != (K.height, K.width):            # a reference rendered smaller (ParseConfig)
        depth = cv2.resize(depth, (K.width, K.height), interpolation=cv2.INTER_NEAREST)
        labels = cv2.resize(labels, (K.width, K.height), interpolation=cv2.INTER_NEAREST)
    mask = (labels > 0) & (labels != LABELS["forearm"])
    if not mask.any():
        return
    hand = region_points(depth, mask, K, pose.palm_center, cfg.hand_reach_m)
    data = FrameData.build(hand, K, cfg.refine.max_points, slack_px=cfg.refine.silhouette_slack_px)
    res = tracker.refiner.refine(pose, data, iterations=1)
    tracker.refiner.finger_search(res.pose, data)
    tracker.refiner.shape_system(res.pose, data)
    tracker.fit_measure.measure(res.pose, hand, K, max_points=cfg.fit_points,
                                distances=res.distances, kin=tracker.model.forward(res.pose))


if __name__ == "__main__":
    print(f"tracker.warmup: the tracker's inner loops are compiled ({warm():.1f} s)")
