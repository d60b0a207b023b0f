"""The per-frame tracker: the loop of the paper's Fig. 1, closed against the depth.

detect (section 5) -> parse against the previous pose (section 6) -> fingertips (section 7) ->
global rotation and IK (section 8) -> beyond the paper, the whole pose refined against the
depth (tracker.refine) and its fit measured (tracker.fit); the fitted pose is the next frame's
reference. The tracker starts itself on the first frame with a hand, and starts again by itself
when the hand has been lost. A start, or a fit that stays bad, tries several candidate poses
(tracker.hypotheses) and keeps the one that explains the depth best.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from .camera import Intrinsics, project
from .clean import drop_flying_pixels, reduce_depth
from .config import TrackerConfig
from .detect import Detection, HandDetector
from .fingertips import FingertipDetector, FingertipResult
from .fit import Fit, FitMeasure, HandPoints, reference_pieces, region_points
from .hypotheses import start_poses
from .model import (ANGLE_NAMES, FINGERS, HandModel, HandShape, Pose, euler_to_matrix, matrix_to_euler,
                    rotation_angle)
from .open_hand import open_hand_fingertips, open_hand_pose, start_scales
from .parse import HandParser
from .pose import PoseEstimator
from .refine import FrameData, PoseRefiner, image_offsets
from .shape import ShapeEstimator
from .warmup import load_kernels

STAGES = ("detect", "parse", "fingertips", "pose", "refine", "fit", "shape")


@dataclass
class HandState:
    """What the tracker knows after one frame (the track output of docs/conventions.md, plus arrays)."""

    frame: int
    t: float
    hand_found: bool
    pose: Pose | None = None
    fingertips: dict = field(default_factory=lambda: {f: None for f in FINGERS})     # (3,) m | None
    fingertips_px: dict = field(default_factory=lambda: {f: None for f in FINGERS})  # (u, v) | None
    model_fingertips: dict = field(default_factory=dict)                           # (3,) m
    labels: np.ndarray | None = None          # uint8 part labels of the hand (working resolution)
    points: np.ndarray | None = None          # (N, 3) hand points (m)
    timing_ms: dict = field(default_factory=dict)
    initialized: bool = False                 # True on a frame where the tracker (re)started
    detection: Detection | None = None
    tips: FingertipResult | None = None
    fit: Fit | None = None                    # how well the pose explains the frame
    shape: HandShape | None = None            # the hand's size and side
    targets: dict = field(default_factory=dict)   # the 3D targets the model's tips were fitted to
    start: dict | None = None                 # at a start: each candidate's score, the kept one's name
    fitted: dict = field(default_factory=dict)    # what the pose stage fitted each finger to

    def to_json(self) -> dict:
        """One line of the track output (docs/conventions.md)."""
        def vec(x):
            return None if x is None else [float(c) for c in x]
        out = {"frame": self.frame, "t": float(self.t), "hand_found": self.hand_found}
        if self.hand_found and self.pose is not None:
            out.update(self.pose.to_json())
        else:
            out.update({"palm_center": None, "global_rotation_deg": None, "angles_deg": None})
        out["fingertips"] = {f: vec(self.fingertips.get(f)) for f in FINGERS}
        out["fingertips_px"] = {f: vec(self.fingertips_px.get(f)) for f in FINGERS}
        out["model_fingertips"] = {f: vec(self.model_fingertips.get(f)) for f in FINGERS} \
            if self.model_fingertips else {f: None for f in FINGERS}
        if self.shape is not None:
            out["hand_shape"] = self.shape.to_json()
        out["fit"] = (self.fit or Fit.none()).to_json()
        out["timing_ms"] = {k: round(float(v), 3) for k, v in self.timing_ms.items()}
        return out


class Tracker:
    """Full 27-DOF hand tracker over a depth stream.

    Parameters
    ----------
    intrinsics : Intrinsics
        Of the depth frames given to :meth:`update` (any resolution).
    hand : "right" | "left"
    config : TrackerConfig
    shape : HandShape, optional
        Hand size; its ``hand`` is overridden by ``hand``.
    parse_mode, pose_mode : str
        ``"paper"`` for the paper's methods as published; ``"ours"`` adds what the benchmarks
        showed helps (see :mod:`tracker.parse` and :mod:`tracker.pose`).
    fps : float
        Frame rate, for the time stamps when :meth:`update` is given none.
    calibrate : bool
        Estimate the hand's shape while tracking, starting from ``shape`` (tracker.shape);
        False keeps ``shape`` as given.
    fix_scale : bool
        When calibrating, keep the scale of ``shape`` and fit only the finger lengths.
    mixed_judged : bool
        The frames were resized from the camera's and their mixed readings dropped at its
        resolution (:func:`app.sources.fit_depth`): readings between two surfaces are then
        not looked for again (tracker.clean).
    """

    def __init__(self, intrinsics: Intrinsics, hand: str = "right", config: TrackerConfig = TrackerConfig(),
                 shape: HandShape | None = None, parse_mode: str = "ours", pose_mode: str = "ours",
                 fps: float = 30.0, calibrate: bool = True, fix_scale: bool = False,
                 mixed_judged: bool = False):
        if hand not in ("right", "left"):
            raise ValueError(f"hand must be 'right' or 'left', got {hand!r}")
        shape = shape or HandShape()
        # frames wider than config.max_width are tracked at a whole fraction of their size
        # (the paper's 320 x 240); pixel outputs are given back at the input's resolution
        self.K_input = intrinsics
        self._step = max(1, int(np.ceil(intrinsics.width / config.max_width)))
        s = self._step
        self.K = intrinsics if s == 1 else intrinsics.scaled(intrinsics.width // s, intrinsics.height // s)
        intrinsics = self.K
        self.config = config
        self._mixed_judged = mixed_judged
        self.model = HandModel(replace(shape, hand=hand))
        self.detector = HandDetector(intrinsics, config.detect)
        self.parser = HandParser(intrinsics, self.model, config.parse)
        self.parse_mode, self.pose_mode, self.fps = parse_mode, pose_mode, fps
        self._use_model(self.model)
        self.shape_estimator = ShapeEstimator(config.shape, fix_scale=fix_scale, frozen=not calibrate)
        self.frame = 0
        self._pose: Pose | None = None
        self._previous: Pose | None = None
        self._lost = 0
        self._bad = 0                 # consecutive frames whose fit is not ok
        self._reference = None        # the parsing's reference render of the last _track
        self._last_t = -np.inf
        load_kernels(self)            # (numba's cache, loaded now rather than on the first frame)

    @property
    def hand(self) -> str:
        return self.model.shape.hand

    def _use_model(self, model: HandModel) -> None:
        """Give the stages that depend on the hand's shape this model."""
        cfg = self.config
        self.model = model
        self.parser.set_model(model)
        self.fingertip_detector = FingertipDetector(cfg.fingertips, scale=model.shape.scale, model=model)
        # the paper's own pose stage keeps its eq. (1)
        pose_cfg = cfg.pose if self.pose_mode != "paper" else replace(cfg.pose, tilt_range_deg=None)
        self.estimator = PoseEstimator(self.K, model, pose_cfg)
        self.fit_measure = FitMeasure(model, cfg.fit)
        self.refiner = PoseRefiner(model, cfg.refine, skin=self.fit_measure.skin)

    def set_shape(self, shape: HandShape) -> None:
        """Track a hand of this size and finger lengths from now on (its side is kept)."""
        self._use_model(HandModel(replace(shape, hand=self.hand)))

    def recalibrate(self) -> None:
        """Estimate the hand's shape anew from the coming frames (another user's hand)."""
        self.shape_estimator.reset()

    def reset(self) -> None:
        """Forget the hand: the next frame with a hand starts the tracker again."""
        self._pose = self._previous = None
        self._lost = self._bad = 0
        self.detector.reset()

    def close(self) -> None:
        """Release the parser's renderer. Call it from the thread that made the tracker: its
        OpenGL context belongs to that thread."""
        self.parser.close()

    def __enter__(self) -> "Tracker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- per frame
    def update(self, depth_mm: np.ndarray, t: float | None = None) -> HandState:
        """Track one depth frame (mm, 0 = no reading) and return the hand's state."""
        depth_mm = np.asarray(depth_mm)
        Ki = self.K_input
        if depth_mm.shape != (Ki.height, Ki.width):
            raise ValueError(f"depth frame is {depth_mm.shape[1] if depth_mm.ndim == 2 else '?'} x "
                             f"{depth_mm.shape[0]}, the tracker's intrinsics are {Ki.width} x {Ki.height}")
        s = self._step
        t_start = time.perf_counter()
        if s > 1:   # pixel (u', v') of the working image is the centre of the input's block
            depth_mm = reduce_depth(depth_mm, s, Ki.fx, self.config.clean)
        # a binned frame's mixed readings were judged at the camera's resolution (tracker.clean)
        depth_mm = drop_flying_pixels(depth_mm, self.K.fx, self.config.clean,
                                      between=s == 1 and not self._mixed_judged)
        timing = {"clean": (time.perf_counter() - t_start) * 1e3}
        frame = self.frame
        self.frame += 1
        t = frame / self.fps if t is None else float(t)
        t0 = time.perf_counter()
        det = self.detector.detect(depth_mm)
        timing["detect"] = (time.perf_counter() - t0) * 1e3
        if not det.found:
            self._lost += 1
            if self._lost > self.config.lost_frames:
                self._pose = self._previous = None
            timing["total"] = (time.perf_counter() - t_start) * 1e3
            return HandState(frame=frame, t=t, hand_found=False, timing_ms=timing, detection=det,
                             shape=self.model.shape)
        self._lost = 0
        init = self._pose is None
        predicted = None if init else self._predicted()
        if not init and (t - self._last_t > self.config.restart_gap_s or self._jumped(det, predicted)):
            init = True
        # a fit bad for recover_after frames: start again, and again after 2, 4, 8 ... times
        # as many (a hand the model cannot explain must not cost a start every frame)
        r = self.config.hypotheses.recover_after
        k, rest = divmod(self._bad, r)
        recover = not init and k > 0 and rest == 0 and (k & (k - 1)) == 0
        if init or recover:
            # a start: this detection and the frame's other plausible objects (a body can be
            # nearer than the hand), each started (the first start of a hand whose shape is
            # not yet estimated also at the scales its open hand suggests); the one whose pose
            # explains the depth best
            dets = [det]
            if self.config.start_detections > 1:
                dets += self.detector.alternatives(depth_mm, det, self.config.start_detections - 1)
            scales = self._start_scales(det) if init else [self.model.shape.scale]
            # a recovery also starts afresh, as the first frame does (the open hand named by
            # its tips): the last pose, wrong, leads the parsing astray
            fresh = [init] if init or not self.config.hypotheses.recover_fresh else [False, True]
            best = None
            for c in dets:
                for scale, how in [(s, f) for s in (scales if c is dets[0] else scales[:1]) for f in fresh]:
                    if scale != self.model.shape.scale:
                        self.set_shape(replace(self.model.shape, scale=scale))
                    st, res, data = self._start(c, depth_mm, timing, how)
                    # the mean capped data-to-model distance (a median lets a body's broad
                    # surface pass for a hand lying on it) and the fit's model-to-data share
                    score = np.inf if res is None else \
                        res.data_mm * 1e-3 / self.config.refine.score_scales[0] + \
                        st.fit.model_to_data / self.config.fit.max_model_to_data
                    if best is None or score < best[0]:
                        best = (score, c, st, data, self._stages())
            _, det, state, data, stages = best
            self._use_stages(stages)
            if det is not dets[0]:
                self.detector.accept(det)
        else:
            state = self._track(det, predicted, timing, depth_mm)
            _, data = self._close_loop(state, det, depth_mm, timing, start=False, predicted=predicted)
        self._bad = 0 if state.fit.holds(self.config.fit) else self._bad + 1
        t_shape = time.perf_counter()
        if data is not None:
            self._calibrate(state, data)
        timing["shape"] = (time.perf_counter() - t_shape) * 1e3
        state.frame, state.t, state.initialized = frame, t, init
        self._last_t = t
        if s > 1:
            # the working pixel's centre is the input's s u' + (s - 1) / 2 (Intrinsics.scaled)
            state.fingertips_px = {f: (None if p is None else np.asarray(p, float) * s + (s - 1) / 2)
                                   for f, p in state.fingertips_px.items()}
        # the motion of a start (a recovery too) is unknown: the pose before it was wrong
        self._previous, self._pose = (None if init or recover else self._pose), state.pose.copy()
        timing["total"] = (time.perf_counter() - t_start) * 1e3
        state.timing_ms = timing
        return state

    def _start_scales(self, det: Detection) -> list[float]:
        """The scales a start tries: the current one and, before the shape is estimated, on
        an open hand, those its palm circle and its fingers' reach suggest
        (:func:`~tracker.open_hand.start_scales`); the fit of each start chooses. (A start on
        a hand 10 % smaller than the model otherwise bends the model's fingers to its tips,
        and the shape's estimate takes a second to undo it; one 20 % smaller goes astray.)"""
        est, cur = self.shape_estimator, self.model.shape.scale
        if est.frozen or est.steps or est.fix_scale or det.palm_radius_m <= 0:
            return [cur]
        # only an open hand: fingers folded over the palm widen its circle
        tips = open_hand_fingertips(det, self.K.fx, self.config.fingertips, cur)
        return [cur] if tips is None else start_scales(tips, det, self.model, self.config.shape)

    def _stages(self) -> tuple:
        """The stages that depend on the hand's shape (restored by :meth:`_use_stages`)."""
        return self.model, self.fingertip_detector, self.estimator, self.fit_measure, self.refiner

    def _use_stages(self, stages: tuple) -> None:
        self.model, self.fingertip_detector, self.estimator, self.fit_measure, self.refiner = stages
        self.parser.set_model(self.model)

    def _start(self, det: Detection, depth_mm: np.ndarray, timing: dict, init: bool):
        """The paper's stages on a (re)start, then the start's candidates against the depth
        (:meth:`_close_loop`); a recovery (a fit bad for a few frames) starts from the
        prediction. Returns the state, the refinement's result and the frame's data."""
        cfg = self.config
        ref = self._initial_pose(det) if init else self._predicted()
        # on a (re)start the parsing's labels rest on a guessed pose: an open hand's tips are
        # named by their order around the palm instead (tracker.open_hand)
        named = open_hand_fingertips(det, self.K.fx, cfg.fingertips, self.model.shape.scale) if init else None
        if named is not None:   # the open hand that fits them starts the tracker
            ref = open_hand_pose(named, det, self.model, self.estimator.limits_deg)
        for _ in range(cfg.init_passes if init else 1):
            state = self._track(det, ref, timing, depth_mm, named)
            ref = state.pose
        res, data = self._close_loop(state, det, depth_mm, timing, named=named is not None, start=True)
        return state, res, data

    # ---- beyond the paper: the pose against the depth
    def hand_points(self, det: Detection, depth_mm: np.ndarray, reference=None) -> HandPoints:
        """The tracker's hand: the detected object's readings within ``hand_reach_m`` of the
        detected palm centre (at the working resolution). With the parsing's ``reference``
        (the last pose's model, aligned to this frame: a tracked frame), also the readings
        on its fingers within ``reference_join_mm`` of its depth."""
        mask = det.object_mask if det.object_mask is not None else det.mask
        cfg = self.config
        if reference is not None and cfg.reference_join_mm > 0:
            mask = mask | reference_pieces(depth_mm, mask, reference, cfg.reference_join_mm,
                                           cfg.reference_join_px, cfg.reference_join_max_px,
                                           cfg.detect.jump_mm)
        return region_points(depth_mm, mask, self.K, det.palm_center,
                             cfg.hand_reach_m * self.model.shape.scale)

    def _others(self, det: Detection) -> dict[str, Pose]:
        """Starts beside the stages' pose: the forearm's open-hand guess and the last pose."""
        out = {"forearm": self._initial_pose(det)}
        if self._pose is not None:
            out["previous"] = self._pose
        return out

    def _close_loop(self, state: HandState, det: Detection, depth_mm: np.ndarray, timing: dict,
                    start: bool, named: bool = False, predicted: Pose | None = None):
        """Refine ``state.pose`` against the frame (after candidate starts when ``start``) and
        measure its fit; updates ``state`` in place and returns the refinement's result and
        the frame's data (None, None without a refinement). ``named``: the tips are an open
        hand's, named by their order (tracker.open_hand), and count in the choice of a start."""
        cfg = self.config
        t0 = time.perf_counter()
        hand = self.hand_points(det, depth_mm, None if start else self._reference)
        distances = res = data = kin = None
        if cfg.refine_pose and hand.found:
            data = FrameData.build(hand, self.K, cfg.refine.max_points,
                                   slack_px=cfg.refine.silhouette_slack_px, seed=self.frame)
            pose, tips = state.pose, state.targets
            if start:
                # candidates refined briefly; the best few (HypothesisConfig.finalists) each
                # get the per-finger grid search and the whole refined on, and the best of those
                # is kept. The tips of an open hand named by their order
                # (tracker.open_hand) hold the model's tips throughout and their fingers are not
                # searched; other tips, named by labels that rest on a guess, are not used
                named = tips if named else None
                brief, scores = [], {}
                for name, cand in start_poses(pose, self.model, cfg.hypotheses, self._others(det)):
                    r = self.refiner.refine(cand, data, tips=named,
                                            iterations=cfg.hypotheses.brief_iterations)
                    cost = cfg.hypotheses.back_cost if name == "back" else 0.0
                    scores[name] = self.refiner.score(r, named) + cost
                    brief.append((scores[name], len(brief), name, r, cost))
                held = [f for f in FINGERS if named and named.get(f) is not None]
                best, final = None, {}
                for _, _, name, r, cost in sorted(brief)[:max(1, cfg.hypotheses.finalists)]:
                    pose = self.refiner.finger_search(r.pose, data, held=held)
                    r = self.refiner.refine(pose, data, tips=named, iterations=cfg.refine.start_iterations)
                    final[name] = self.refiner.score(r, named) + cost
                    if best is None or final[name] < best[0]:
                        best = (final[name], r, name)
                state.start = {"kept": best[2], "scores": scores, "final_scores": final}
                res = best[1]
            else:
                # a finger the pose stage had nothing to fit to (it then curls it a little
                # toward a fist) starts from the last refined pose instead: the refinement
                # sees it, where it is seen at all
                if self._pose is not None and "predicted" in state.fitted.values():
                    ch = self.refiner.chains
                    free, last = ch.free_of(pose.angles), ch.free_of(self._pose.angles)
                    alone = np.array([state.fitted.get(f) == "predicted" for f in FINGERS])
                    pose = pose.copy()
                    pose.angles = ch.angles_of(np.where(alone[:, None], last, free), pose.angles)
                res = self._refine_tracked(pose, data, tips, predicted)
            state.pose, distances = res.pose, res.distances
            kin = self.model.forward(state.pose)
            state.model_fingertips = {f: kin.fingertips[i] for i, f in enumerate(FINGERS)}
        t1 = time.perf_counter()
        # data to model from the refinement's distances (a sample of the hand's points)
        state.fit = self.fit_measure.measure(state.pose, hand, self.K, max_points=cfg.fit_points,
                                             distances=distances, kin=kin) if hand.found else Fit.none()
        state.shape = self.model.shape
        timing["refine"] = timing.get("refine", 0.0) + (t1 - t0) * 1e3
        timing["fit"] = timing.get("fit", 0.0) + (time.perf_counter() - t1) * 1e3
        return res, data

    def _refine_tracked(self, pose: Pose, data: FrameData, tips: dict, predicted: Pose | None):
        """The refinement of a tracked frame from the stages' ``pose`` and from the motion's
        ``predicted`` pose, with the other starts it tries when they may do better (the
        predicted rotation on a fast turn, the per-finger search); the best-scored result."""
        cfg = self.config
        tips = self._trusted_tips(tips, predicted) if cfg.refine.tracked_tip_weight > 0 else None

        def refined(start: Pose, iterations: int | None = None):
            return self.refiner.refine(start, data, iterations=iterations, image_tips=tips)

        def better(res, start: Pose, iterations: int | None = None):
            other = refined(start, iterations)
            return other if self.refiner.score(other) < self.refiner.score(res) else res

        res = refined(pose)
        if cfg.refine_prediction and predicted is not None:
            # the stages' pose goes where the labels, parsed against the last pose, lead: on a
            # real hand seen still it walks away (rz a few degrees a frame, the fingers' spread
            # making up for it) and the fit hardly tells. The last pose, moved on as the
            # motion predicts, is refined too; the better is kept
            res = better(res, predicted, cfg.refine.prediction_iterations)
        # a fast turn leaves the stages behind: the motion's predicted rotation is tried too
        if predicted is not None and cfg.turn_check_deg is not None and np.degrees(rotation_angle(
                euler_to_matrix(*pose.rotation) @ euler_to_matrix(*predicted.rotation).T)) > cfg.turn_check_deg:
            turned = pose.copy()
            turned.rotation = predicted.rotation.copy()
            res = better(res, turned)
        if cfg.keep_last and self._pose is not None:
            # the last pose as it stands, unrefined: on a real hand held still the refinements
            # drift from it (their energy's minimum lies a little off the hand, and a few
            # pixels a frame add up: all five tips 20 to 130 px away within a second), while
            # it fits better by the score that chooses
            res = better(res, self._pose, 0)
        n = cfg.refine.tracked_search_points
        if n:
            # the paper stages fold a finger they cannot see well (on a tilted palm, or a bent
            # wrist), anew on every frame, and a few iterations do not unfold it: each finger
            # is tried on the start's grid of flexions (on fewer points), and as the last frame
            # had it; a trusted tip keeps its finger near it
            light = replace(data, dense=data.points[::max(1, -(-len(data.points) // n))])
            searched = self.refiner.finger_search(res.pose, light, last=predicted, tips=tips)
            if not np.array_equal(searched.angles, res.pose.angles):
                res = better(res, searched)
        return res

    def _trusted_tips(self, tips: dict, predicted: Pose | None) -> dict | None:
        """The detected tips that a tracked frame's refinement holds the model's tips to: those
        within ``RefineConfig.tracked_tip_gate_m`` (in the image, in metres at the tip's depth)
        of where the motion's prediction puts the model's. A tip farther off is more often a
        curled finger's knuckle taken for its tip than a finger that moved so far in 1/30 s."""
        names = [f for f in FINGERS if tips and tips.get(f) is not None]
        if not names or predicted is None:
            return None
        model_tips = self.model.forward(predicted).fingertips[[FINGERS.index(f) for f in names]]
        off = image_offsets(model_tips, np.array([tips[f] for f in names], float), self.K)
        near = np.hypot(off[:, 0], off[:, 1]) < self.config.refine.tracked_tip_gate_m
        return {f: tips[f] for f, ok in zip(names, near) if ok} or None

    def _calibrate(self, state: HandState, data: FrameData) -> None:
        """Sum this frame into the shape's estimate when it fits and shows the open hand well
        (once the estimate came near, any frame that fits); step the shape when enough frames
        are summed (tracker.shape)."""
        est, cfg = self.shape_estimator, self.config.shape
        if est.frozen:
            if self._bad >= cfg.thaw_after:
                est.reset()
            return
        if not state.fit.holds(self.config.fit):
            return
        flex = np.degrees(self.refiner.chains.free_of(state.pose.angles)[:, [0, 2]]).mean(1)
        straight = int((flex < cfg.straight_deg).sum())
        # until the estimate first comes near the answer, only frames that show the fingers
        # straight; from then on any frame that fits (a folded finger's segments show its length)
        if not (cfg.folded_once_near and est.came_near) and straight < cfg.straight_fingers:
            return
        # the build (fingers' thickness, palm's width), when estimated, only from frames with
        # every finger straight: curled fingers pressed together pass for thick ones
        build = est.estimates_build and straight >= cfg.build_straight_fingers
        est.add(*self.refiner.shape_system(state.pose, data, build=build))
        if est.due:
            self.set_shape(est.step(self.model.shape))

    def _track(self, det: Detection, ref: Pose, timing: dict, depth_mm: np.ndarray,
               named: dict | None = None) -> HandState:
        t1 = time.perf_counter()
        ctx = self.parser.prepare(det, ref)
        self._reference = ctx.reference
        labels = self.parser.classify(ctx, self.parse_mode).labels
        t2 = time.perf_counter()
        tips = self.fingertip_detector.detect(det, labels, bases=self.model.finger_bases(ctx.pose))
        if named is not None:
            tips.tips = named
        t3 = time.perf_counter()
        positions = {f: (tips.tips[f].position if f in tips.tips else None) for f in FINGERS}
        res = self.estimator.estimate(det, labels, positions, ref, prior=None, mode=self.pose_mode,
                                      rotation_hint=ctx.pose.rotation, depth_mm=depth_mm,
                                      rotation=None if named is None else ref.rotation,
                                      forearm_rz=self.config.forearm_rz or not self.config.refine_pose)
        t4 = time.perf_counter()
        for k, dt in zip(STAGES[1:4], (t2 - t1, t3 - t2, t4 - t3)):
            timing[k] = timing.get(k, 0.0) + dt * 1e3
        model_tips = self.model.forward(res.pose).fingertips
        # a tip the pose stage did not believe (a curled finger's knuckle) is not reported
        kept = {f for f in FINGERS if f in tips.tips and (res.fitted[f] == "tip" or named is not None)}
        return HandState(
            frame=0, t=0.0, hand_found=True, pose=res.pose,
            fingertips={f: (positions[f] if f in kept else None) for f in FINGERS},
            fingertips_px={f: (tips.tips[f].pixel if f in kept else None) for f in FINGERS},
            model_fingertips={f: model_tips[i] for i, f in enumerate(FINGERS)},
            labels=labels, points=det.points, detection=det, tips=tips,
            targets={f: (res.targets or {}).get(f) if f in kept else None for f in FINGERS},
            fitted=res.fitted)

    def _forearm_rz(self, det: Detection) -> float | None:
        """rz that points the fingers away from the detected forearm (None without one)."""
        if det.forearm_dir is None:
            return None
        du, dv = -np.asarray(det.forearm_dir, float)           # palm -> fingers, in the image
        lim = np.radians(self.estimator.limits_deg[2])
        return float(np.clip(np.arctan2(-du, -dv), *lim))      # eq. (8) with y up

    def _initial_pose(self, det: Detection) -> Pose:
        """An open hand at the detected palm centre, fingers away from the forearm."""
        rz = self._forearm_rz(det)
        return Pose(det.palm_center.copy(), np.array([0.0, 0.0, rz or 0.0]), np.zeros(len(ANGLE_NAMES)))

    def _jumped(self, det: Detection, ref: Pose) -> bool:
        """The hand is far from where the last pose puts it (a cut, or frames far apart)."""
        cfg = self.config
        if np.linalg.norm(det.palm_center - ref.palm_center) > cfg.restart_jump_m:
            return True
        turn = self.estimator.forearm_turn(det, ref, both=True)
        return turn is not None and abs(turn) > np.radians(cfg.restart_turn_deg)

    def _predicted(self) -> Pose:
        """The reference for this frame: the last pose, moved on by a damped share of its change
        (the turn composed as a rotation, so rz crossing +-180 deg is a small turn)."""
        p = self._pose.copy()
        if self._previous is not None:
            k = self.config.prediction_gain
            p.palm_center = p.palm_center + k * (self._pose.palm_center - self._previous.palm_center)
            R1, R0 = euler_to_matrix(*self._pose.rotation), euler_to_matrix(*self._previous.rotation)
            turn = cv2.Rodrigues(R1 @ R0.T)[0] * k
            p.rotation = matrix_to_euler(cv2.Rodrigues(turn)[0] @ R1)
        return p

    def model_fingertips_px(self, state: HandState) -> dict:
        """The model fingertips of ``state`` in pixels of the input frames."""
        if not state.hand_found:
            return {f: None for f in FINGERS}
        return {f: project(np.asarray(p)[None], self.K_input)[0] for f, p in state.model_fingertips.items()}
