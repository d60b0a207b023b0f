"""Compile the tracker's inner loops (tracker.kernels) ahead of its first use.

numba compiles each loop the first time it is called and keeps the machine code in
``tracker/__pycache__``; without that cache the first frame a tracker sees takes about 15 s
on a 2-core machine. ``scripts/setup.sh`` runs this module once after installing (and again
when ``tracker/kernels.py`` changes), so that the app's and the tests' first frames are quick:
it tracks a few rendered frames of both hands, which calls every loop with the array types
the tracker uses.

    python -m tracker.warmup
"""

from __future__ import annotations

import time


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


if __name__ == "__main__":
    print(f"tracker.warmup: the tracker's inner loops are compiled ({warm():.1f} s)")
