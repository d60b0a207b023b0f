"""The hand's size and finger lengths, estimated while tracking (beyond the paper).

The model is one adult hand; a hand 8 % smaller already triples the paper's error. Following
the online personalization of Tkach et al. (2017), the shape is fitted to the same energy as
the pose (:mod:`tracker.refine`): on each frame that shows the open hand well (and, once the
estimate has come near the answer, on any frame that fits: a folded finger's segments show
its length, where a straight one too long is bent a little to fit), the normal
equations of a shape change, with that frame's pose marginalized out
(:meth:`~tracker.refine.PoseRefiner.shape_system`), are summed; after ``window`` such frames
the summed system gives the shape step, the model is rebuilt with it and the sums start
again. Near the answer the windows grow (to ``max_window``), so the sensor's noise averages
out; once a step over the longest window moves the shape by less than ``settle``, the shape
is frozen. It thaws when the fit stays bad (another user's hand).

The prior toward the model's proportions counts once a frame until the estimate first comes
near the answer (the scale's big first steps: the finger factors would otherwise take up part
of its error and keep it), then once a window, as in the MAP of the window's frames. A
finger's length shows in a frame only through the few points and skin samples at its tip,
about a third of the prior's weight (H about 1e-5 on the diagonal against ``prior_finger``
3e-5), so with the prior once a frame throughout the estimate settled where the two balance,
a quarter of the way from 1 (a finger 7.7 % short was estimated 1.7 % short). Keeping the
earlier windows' information as well (the MAP of every frame seen) did better on an exact
quadratic, but not on the depth: far from the answer the windows' linearizations see only
part of the way, and a hand 10 % smaller than the model then settled 4 to 5 % off.

Unknowns: the overall scale s, the five finger length factors k_f and the build of
:class:`~tracker.model.HandShape` (the fingers' thickness t and the palm's width w, relative to
the scaled model's); a finger whose tip is not in view hardly constrains its factor, which a
prior then holds near 1. Every visible finger's surface shows t, and the palm's sides show w:
a hand as long as the model's but with fingers 15 % thinner, tracked with the model's, had 2.3
to 2.9 deg of local error against 0.8 to 1.2 told its build (bench variation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import ShapeConfig
from .model import FINGERS, HandShape

#: the unknowns: scale, the five finger length factors, finger thickness, palm width
N_SHAPE = 8


@dataclass
class ShapeEstimator:
    """Sums of the shape's normal equations over frames, and the resulting shape.

    Parameters
    ----------
    config : ShapeConfig
    fix_scale : bool
        Keep the scale as given (``track --hand-scale``); only the finger factors are fitted.
    """

    config: ShapeConfig = field(default_factory=ShapeConfig)
    fix_scale: bool = False
    frozen: bool = False
    frames: int = 0              # frames summed since the last step
    steps: int = 0               # steps taken since the estimator (re)started
    window: int = 0              # frames the next step waits for (0: config.window)
    came_near: bool = False      # a step has come near the answer (the windows grew) since the start
    build_frames: int = 0        # frames summed since the last step that show the build
    H: np.ndarray = field(default_factory=lambda: np.zeros((N_SHAPE, N_SHAPE)))
    g: np.ndarray = field(default_factory=lambda: np.zeros(N_SHAPE))

    def reset(self) -> None:
        """Estimate anew (a bad fit that stays: perhaps someone else's hand)."""
        self.frozen, self.frames, self.steps, self.window, self.came_near = False, 0, 0, 0, False
        self.build_frames = 0
        self.H, self.g = np.zeros((N_SHAPE, N_SHAPE)), np.zeros(N_SHAPE)

    @property
    def estimates_build(self) -> bool:
        """The fingers' thickness or the palm's width is estimated (ShapeConfig)."""
        return self.config.estimate_thickness or self.config.estimate_palm_width

    def add(self, H: np.ndarray, g: np.ndarray) -> None:
        """One frame's normal equations (PoseRefiner.shape_system): (8, 8) and (8,) with the
        build, or (6, 6) and (6,) of the size alone (the frame says nothing of the build)."""
        n = len(g)
        self.H[:n, :n] += H
        self.g[:n] += g
        self.frames += 1
        self.build_frames += int(n == N_SHAPE)

    @property
    def due(self) -> bool:
        """Enough frames are summed for a step."""
        return not self.frozen and self.frames >= (self.window or self.config.window)

    def step(self, shape: HandShape) -> HandShape:
        """The shape moved by the summed system's step (bounded, under a prior toward the
        model's proportions); starts new sums, and freezes once the step is small."""
        cfg = self.config
        k = np.array([dict(shape.finger_scale).get(f, 1.0) for f in FINGERS])
        cur = np.concatenate([[shape.scale], k, [shape.finger_thickness, shape.palm_width]])
        # prior: the finger factors and the build toward 1 (their relative change), the scale free
        P = np.diag(np.concatenate([[cfg.prior_scale], np.full(5, cfg.prior_finger), np.full(2, cfg.prior_build)]))
        window = self.window or cfg.window
        n = max(self.frames, 1)
        # until the estimate first comes near the answer (the scale moving), the prior counts
        # once a frame: it holds the finger factors, which would otherwise take up part of the
        # scale's error and keep it; from then on, once a window, so that a finger's own
        # length can show
        per = 1 if self.came_near else n
        H = self.H / n + P * per / n
        g = self.g / n + P @ np.concatenate([[0.0], cur[1:] - 1.0]) * per / n
        # the build is kept as it is when not estimated, or when no frame of the window showed it
        held = [0] if self.fix_scale else []
        held += [i for i, on in ((6, cfg.estimate_thickness), (7, cfg.estimate_palm_width))
                 if not (on and self.build_frames)]
        free = np.setdiff1d(np.arange(N_SHAPE), held)     # the others are kept as they are
        # far from the answer the step is taken with a gain; near it (a small step), with
        # none, and over ever longer windows, so that the sensor's noise averages out
        gain = cfg.step_gain if window == cfg.window else 1.0
        rel = np.zeros(N_SHAPE)                           # relative change of each unknown
        rel[free] = -gain * np.linalg.solve(H[np.ix_(free, free)], g[free])
        rel = np.clip(rel, -cfg.max_step, cfg.max_step)
        new = cur * (1.0 + rel)
        new[0] = np.clip(new[0], *cfg.scale_range)
        new[1:6] = np.clip(new[1:6], *cfg.finger_range)
        for i, bounds in ((6, cfg.thickness_range), (7, cfg.palm_width_range)):
            if i in free:                    # (a build given and kept stays as it is)
                new[i] = np.clip(new[i], *bounds)
        self.steps += 1
        self.frames, self.build_frames = 0, 0
        self.H, self.g = np.zeros((N_SHAPE, N_SHAPE)), np.zeros(N_SHAPE)
        change = np.max(np.abs(new / cur - 1.0))
        self.window = min(2 * window, cfg.max_window) if change < cfg.near else cfg.window
        self.came_near = self.came_near or self.window > cfg.window
        if (window >= cfg.max_window and change < cfg.settle) or self.steps >= cfg.max_steps:
            self.frozen = True
        return HandShape(scale=float(new[0]), hand=shape.hand,
                         finger_scale=tuple((f, float(v)) for f, v in zip(FINGERS, new[1:6])),
                         finger_thickness=float(new[6]), palm_width=float(new[7]))
