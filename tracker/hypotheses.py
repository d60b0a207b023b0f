"""Several starting poses, at a (re)start and when the fit stays bad (beyond the paper).

The paper starts from one guess, an open hand facing the camera along the forearm, and tracks
from whatever the first frames make of it: on real hands one wrong guess (the back of the hand
toward the camera, fingers curled, the hand turned) is kept for good. Here a start tries
several candidates, each refined briefly against the frame (:mod:`tracker.refine`); the best
few (``HypothesisConfig.finalists``) are searched finger by finger and refined fully, and the
one whose pose then explains the depth best (:mod:`tracker.fit`) is kept.
"""

from __future__ import annotations

import numpy as np

from .config import HypothesisConfig
from .model import HandModel, Pose, euler_to_matrix, matrix_to_euler
from .chains import FingerChains


def _turned(pose: Pose, R: np.ndarray, local: bool) -> Pose:
    """``pose`` turned by ``R``: about the hand's own axes (``local``) or the camera's, through
    the palm centre."""
    G = euler_to_matrix(*pose.rotation)
    out = pose.copy()
    out.rotation = matrix_to_euler(G @ R if local else R @ G)
    return out


def _rot(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return {"y": np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])}[axis]


def start_poses(base: Pose, model: HandModel, config: HypothesisConfig = HypothesisConfig(),
                others: dict[str, Pose] | None = None) -> list[tuple[str, Pose]]:
    """Named candidate poses around ``base`` (the paper stages' pose of this frame).

    ``base`` itself; ``others`` as given (the previous pose, the forearm's open-hand guess);
    the back of ``base``'s hand toward the camera (turned half a circle about its own finger
    axis); ``base`` turned in the image plane by ``rz_steps_deg``; and the fingers of ``base``
    curled by each of ``curl_shares`` of the way to a fist.
    """
    out = [("stages", base)]
    out += list((others or {}).items())
    out.append(("back", _turned(base, _rot("y", np.pi), local=True)))
    for a in config.rz_steps_deg:
        out.append((f"rz{a:+.0f}", _turned(base, _rot("z", np.radians(a)), local=False)))
    ch = FingerChains(model)
    fist = np.clip(np.radians(np.asarray(config.curled_free_deg, float)), ch.lo, ch.hi)
    free = ch.free_of(base.angles)
    for k in config.curl_shares:
        p = base.copy()
        p.angles = ch.angles_of(free + k * (fist - free), base.angles)
        out.append((f"curl{k:.1f}", p))
    return out
