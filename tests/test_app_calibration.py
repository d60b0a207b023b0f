"""The meters' ranges and the calibration flow; the session's calibration, hand shape and
Recalibrate in the playing thread; the fit and hand length in the page's status."""

import threading
from types import SimpleNamespace

import numpy as np
import pytest

from app.calibration import Calibrator, FingerRanges
from app.config import AppConfig, CalibrationConfig
from app.fingers import FingerPlay
from app.gestures import GestureRecognizer, observe
from app.instrument import Instrument, hand_length_mm
from app.performance import FlexEvent, Performance
from app.sources import DepthFrame, Source
from app.ui import fit_text, shape_text
from tracker.fit import Fit
from tracker.model import FINGERS, HandModel, HandShape

from .fakes import K, FakeTracker, wait_for

FPS = 30.0
MODEL = HandModel()


def calibration_performance(amount=0.5, order=FINGERS, open_s=2.0) -> Performance:
    """The player calibrates: the hand open for ``open_s``, then each finger flexed once."""
    events = [FlexEvent(open_s + 0.2 + k, f, amount, 0.2, hold=0.2, release=0.3) for k, f in enumerate(order)]
    return Performance(events, duration=open_s + len(order) + 1.5)


def states_of(perf):
    out = []
    for pose in perf.poses(FPS):
        tips = MODEL.forward(pose).fingertips
        d = {f: tips[i] for i, f in enumerate(FINGERS)}
        out.append(SimpleNamespace(hand_found=True, pose=pose, fingertips=d, model_fingertips=d,
                                   fit=Fit(3.0, 0.02, True)))
    return out


def raw_flexions(states) -> np.ndarray:
    rec = GestureRecognizer(model=MODEL)
    return np.stack([rec.raw_flexion(observe(i / FPS, s)) for i, s in enumerate(states)])


def test_the_default_ranges_put_the_threshold_on_the_meter():
    r = FingerRanges.default()
    assert r.span_m.tolist() == [0.1] * 5 and not any(r.calibrated)
    assert np.allclose(r.threshold_levels(), 0.4) and np.allclose(r.threshold_levels(2.0), 0.2)
    assert np.allclose(r.levels(np.array([-0.01, 0.0, 0.05, 0.1, np.nan]))[:4], [0.0, 0.0, 0.5, 1.0])
    assert np.isnan(r.levels(np.array([0, 0, 0, 0, np.nan]))[4])


def test_calibration_measures_each_fingers_open_level_and_full_flexion():
    states = states_of(calibration_performance())
    raw = raw_flexions(states)
    cal = Calibrator(FingerRanges.default())
    steps = []
    for i, r in enumerate(raw):
        cal.update(i / FPS, r)
        steps.append(cal.step)
    assert cal.done and cal.flexed.all() and not cal.timed_out
    res = cal.result
    assert all(res.calibrated)
    rest = raw[:int(1.5 * FPS)]
    assert np.allclose(res.open_m, np.percentile(rest, 25, axis=0), atol=1e-9)
    assert np.allclose(res.full_m, raw.max(axis=0), atol=1e-9)       # each finger's own peak
    span = np.subtract(res.full_m, res.open_m)
    assert np.all(span > 0.06)
    assert np.allclose(res.threshold_m, np.clip(0.4 * span, 0.02, 0.07))
    assert steps.index("flex") == int(1.5 * FPS) and cal.summary() == "calibrated " + ", ".join(FINGERS)
    assert np.allclose(res.levels(raw).max(axis=0), 1.0)


def test_a_finger_never_flexed_keeps_its_range_and_a_lost_hand_restarts_the_open_step():
    prev = FingerRanges((0.001,) * 5, (0.09,) * 5, (0.03,) * 5, (True,) * 5)
    states = states_of(calibration_performance(order=("index", "middle", "ring", "pinky")))
    raw = raw_flexions(states)
    cal = Calibrator(prev, CalibrationConfig(flex_timeout_s=6.0))
    cal.update(0.0, raw[0])
    cal.update(0.5, None)                                   # no hand: step 1 starts again
    assert cal.step == "open" and cal.prompt().endswith("hold your hand open in front of the camera")
    for i, r in enumerate(raw):
        cal.update(1.0 + i / FPS, r)
    for t in np.arange(10.0, 14.0, 0.1):                    # the thumb never flexes
        cal.update(t, raw[0])
    assert cal.done and cal.timed_out and cal.flexed.tolist() == [False, True, True, True, True]
    res = cal.result
    assert res.open_m[0] == 0.001 and res.full_m[0] == 0.09 and res.threshold_m[0] == 0.03
    assert res.calibrated[0] and res.full_m[1] != 0.09
    assert cal.summary() == "calibrated index, middle, ring, pinky; thumb not flexed in 6 s, kept as before"


def test_calibrating_silences_notes_then_small_flexions_play():
    small = calibration_performance(amount=0.16)            # a player whose flexions are small
    states = states_of(small)
    config = AppConfig()
    play = FingerPlay(config)
    play.use_model(MODEL)
    before = [n for i, s in enumerate(states) for n in play.update(i / FPS, s).notes]
    assert before == []                                     # 2 to 4 cm: under the 40 mm threshold
    play.use_model(MODEL)
    play.start_calibration()
    during = []
    for i, s in enumerate(states):
        out = play.update(i / FPS, s)
        during += out.notes
        assert out.hand_found and out.fit_ok and out.levels.shape == (5,)
    assert during == [] and not play.calibrating and all(play.ranges.calibrated)
    assert play.prompt() == "calibrated " + ", ".join(FINGERS)
    assert np.all(np.asarray(play.ranges.threshold_m) < 0.035)
    t0 = small.duration
    after = [n.finger for i, s in enumerate(states) for n in play.update(t0 + i / FPS, s).notes]
    assert after == list(FINGERS)                           # the same flexions now play
    play.set_sensitivity(0.5)
    assert np.allclose(play.threshold_levels, np.clip(2 * np.asarray(play.ranges.threshold_m) / play.ranges.span_m, 0, 1))


def test_a_new_model_releases_the_notes_still_sounding():
    states = states_of(Performance([FlexEvent(0.3, "ring", 0.5, 0.2, hold=2.0)], duration=2.0))
    play = FingerPlay(AppConfig())
    play.use_model(MODEL)
    notes = [n.finger for i, s in enumerate(states[:20]) for n in play.update(i / FPS, s).notes]
    assert notes == ["ring"]
    play.use_model(HandModel(HandShape(scale=0.9)))          # another source, another tracker
    assert play.update(20 / FPS, states[20]).released == [3]


# --------------------------------------------------------------------------- the playing thread

class FastSource(Source):
    """Frames as fast as they are read (a realtime source is not paced), on a 30 fps clock."""

    kind, realtime = "camera", True

    def __init__(self, name="fast"):
        super().__init__(name, K, "right", FPS)
        self.i = 0

    def read(self):
        self.i += 1
        return DepthFrame(np.zeros((K.height, K.width), np.float32), (self.i - 1) / FPS, self.i - 1)


class ShapeTracker(FakeTracker):
    """A FakeTracker whose hand shape is estimated: a new scale after its 5th frame."""

    def __init__(self, K, hand, perf=None, shape=None, threads=None):
        super().__init__(K, hand, perf, shape)
        self.shape_estimator = SimpleNamespace(steps=0, frozen=False)
        self.recalibrated, self.threads = 0, threads

    def update(self, depth, t=None):
        state = super().update(depth, t)
        if self.frames == 5 and self.shape_given is None:
            self.model = HandModel(HandShape(scale=0.9))
            self.shape_estimator.steps = 1
        if self.frames == 8 and self.shape_given is None:
            self.shape_estimator.frozen = True
        state.fit = Fit(12.5, 0.31, False) if self.frames % 2 else Fit(3.0, 0.02, True)
        return state

    def recalibrate(self):
        self.recalibrated += 1
        self.threads.append(threading.current_thread().name)


def test_the_sessions_shape_goes_to_the_next_tracker_and_recalibrate_reaches_it():
    perf = calibration_performance()
    built, threads = [], []

    def factory(K, hand, shape=None):
        built.append(ShapeTracker(K, hand, perf, shape, threads))
        return built[-1]

    inst = Instrument(AppConfig(), lambda spec: FastSource(spec), tracker_factory=factory)
    try:
        inst.start(FastSource())
        assert wait_for(lambda: inst.snapshot().frames >= 10 and inst.snapshot().shape_state == "settled")
        snap = inst.snapshot()
        assert snap.hand_length_mm == pytest.approx(0.9 * 190.0, abs=0.5)
        assert inst.session_shape.scale == 0.9
        inst.request_source("another")
        # (the snapshot's frame count runs on over the switch: wait for one of the new tracker's)
        assert wait_for(lambda: len(built) == 2 and built[1].frames >= 3 and
                        inst.snapshot().model is built[1].model)
        assert built[1].shape_given.scale == 0.9                 # the new tracker starts from it
        assert inst.snapshot().shape_state == "estimating"
        assert inst.snapshot().hand_length_mm == pytest.approx(171.0, abs=0.5)
        inst.request("recalibrate")
        assert wait_for(lambda: built[1].recalibrated == 1)
        assert threads == ["instrument"]                          # in the playing thread
        inst.request("calibrate")
        assert wait_for(lambda: not inst.fingers.calibrating and all(inst.fingers.ranges.calibrated), 30)
        assert inst.snapshot().levels.shape == (5,)
        with pytest.raises(ValueError, match="unknown command"):
            inst.request("dance")
    finally:
        inst.stop()


def test_the_status_shows_the_fit_and_the_hand_length():
    assert fit_text(Fit(3.1, 0.04, True)) == " · fit ok"
    assert fit_text(Fit(11.7, 0.42, False)) == " · fit off: data to model 11.7 mm, model to data 42 %"
    assert fit_text(None) == "" and fit_text(Fit.none()) == ""
    # both terms within their bounds, but a third of the hand's points far from the model
    assert fit_text(Fit(6.0, 0.03, True, 0.33)) == " · fit off: 33 % of the hand unexplained"
    snap = SimpleNamespace(hand_length_mm=182.4, shape_state="estimating")
    assert shape_text(snap) == "hand length **182 mm** (estimating)"
    assert "not estimated yet" in shape_text(SimpleNamespace(hand_length_mm=190.0, shape_state="model"))
    assert hand_length_mm(HandModel()) == pytest.approx(190.0, abs=0.5)
    long_middle = HandModel(HandShape(scale=1.1, finger_scale=(("middle", 1.05),)))
    assert 1.1 * 190 < hand_length_mm(long_middle) < 1.1 * 1.05 * 190
