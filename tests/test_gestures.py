"""The gesture recognizer on scripted trajectories (ground-truth fingertips, no tracker)."""

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from app.config import GestureConfig
from app.gestures import GestureRecognizer, Note, observe
from app.gestures_bench import score
from app.performance import FlexEvent, HandMove, Performance, benchmark_performances, melody
from tracker.model import FINGERS, HandModel, HandShape

from .conftest import ROOT

FPS = 30.0
MODEL = HandModel()


def states_of(perf: Performance, model: HandModel = MODEL) -> list:
    out = []
    for pose in perf.poses(FPS):
        tips = model.forward(pose).fingertips
        d = {f: tips[i].copy() for i, f in enumerate(FINGERS)}
        out.append(SimpleNamespace(hand_found=True, pose=pose, fingertips=dict(d), model_fingertips=d))
    return out


def play(perf: Performance, model: HandModel = MODEL, config: GestureConfig = GestureConfig(),
         sensitivity: float | None = None, states=None, every: int = 1) -> list[Note]:
    rec = GestureRecognizer(config, model)
    if sensitivity is not None:
        rec.set_sensitivity(sensitivity)
    notes = []
    states = states if states is not None else states_of(perf, model)
    for i in range(0, len(states), every):
        notes += rec.update(observe(i / FPS, states[i]))
    return notes


def test_each_finger_fires_once_with_a_short_delay():
    events = [FlexEvent(0.5 + i, f, 0.85 if f == "thumb" else 0.5, 0.2) for i, f in enumerate(FINGERS)]
    perf = Performance(events, duration=6.0)
    notes = play(perf)
    assert [n.finger for n in notes] == list(FINGERS)
    for n, e in zip(notes, events):
        assert 0.0 <= n.t - e.t < 0.15
        assert 0.2 <= n.velocity <= 1.0 and n.index == FINGERS.index(n.finger)


def test_moving_hand_fires_nothing():
    moves = [HandMove(0.3, 0.5, (0.12, 0.0, 0.0)), HandMove(1.0, 0.5, (0.0, 0.08, 0.08)),
             HandMove(1.7, 0.6, (0.0, 0.0, 0.0), (0, 0, 45)), HandMove(2.5, 0.6, (0.04, 0, 0), (15, 15, 20))]
    perf = Performance([], duration=3.5, moves=moves)
    # the same moves in the camera frame do displace the fingertips a lot
    states = states_of(perf)
    travel = max(np.linalg.norm(s.model_fingertips["index"] - states[0].model_fingertips["index"])
                 for s in states)
    assert travel > 0.08
    assert play(perf, states=states) == []


def test_a_fast_turn_of_the_hand_holds_notes_and_a_slow_one_does_not():
    # a tracker lags a fast turn of the whole hand, and folds fingers to explain it: while the
    # palm turns faster than max_palm_turn_dps (here 40 deg out in 0.3 s, peak 250 deg/s) no
    # note plays, even of a real flexion; a slow turn (peak 75 deg/s) lets it play
    flex = FlexEvent(1.25, "ring", 0.55, 0.15)
    fast = Performance([flex], duration=2.5, moves=[HandMove(1.0, 0.6, turn_deg=(0, 0, 40))])
    slow = Performance([flex], duration=3.5, moves=[HandMove(0.5, 2.0, turn_deg=(0, 0, 40))])
    assert play(fast) == []
    assert [n.finger for n in play(slow)] == ["ring"]


def test_slow_flexions_fire_nothing():
    events = [FlexEvent(0.3 + 2.4 * i, f, 0.6, 1.1, hold=0.2, release=1.0, fires=False)
              for i, f in enumerate(FINGERS)]
    assert play(Performance(events, duration=12.5)) == []


def test_grasp_fires_nothing():
    events = [FlexEvent(0.5, f, 0.6, 0.2) for f in FINGERS] + [FlexEvent(2.0, f, 0.6, 0.25) for f in FINGERS]
    assert play(Performance(events, duration=3.5)) == []


def test_one_note_per_flexion_rearmed_on_extension():
    held = FlexEvent(0.5, "middle", 0.5, 0.2, hold=2.0)            # held bent for 2 s
    again = FlexEvent(1.2, "middle", 0.3, 0.15, hold=1.0)          # further, without extending
    twice = [FlexEvent(4.0, "ring", 0.5, 0.2, hold=0.1, release=0.25),
             FlexEvent(4.8, "ring", 0.5, 0.2, hold=0.1, release=0.25)]
    notes = play(Performance([held, again] + twice, duration=6.0))
    assert [(n.finger, round(n.t)) for n in notes] == [("middle", 1), ("ring", 4), ("ring", 5)]


def test_two_fingers_in_quick_succession():
    events = [FlexEvent(0.5, "index", 0.5, 0.18), FlexEvent(0.8, "middle", 0.5, 0.18),
              FlexEvent(2.0, "ring", 0.5, 0.18), FlexEvent(2.25, "pinky", 0.55, 0.18)]
    assert [n.finger for n in play(Performance(events, duration=3.5))] == ["index", "middle", "ring", "pinky"]


def test_velocity_follows_the_speed_of_the_flexion():
    fast = play(Performance([FlexEvent(0.5, "index", 0.55, 0.14)], duration=1.5))
    slow = play(Performance([FlexEvent(0.5, "index", 0.45, 0.3)], duration=1.5))
    assert len(fast) == len(slow) == 1
    assert fast[0].velocity > slow[0].velocity + 0.2


def test_sensitivity_sets_the_threshold():
    perf = Performance([FlexEvent(0.5, "index", 0.22, 0.12)], duration=1.5)   # ~4 cm of travel
    assert play(perf, sensitivity=0.5) == []
    assert [n.finger for n in play(perf, sensitivity=2.0)] == ["index"]
    rec = GestureRecognizer()
    rec.set_sensitivity(99)
    assert rec.sensitivity == GestureConfig().sensitivity_range[1]


def test_one_frame_spike_of_the_tracker_fires_nothing():
    perf = Performance([], duration=2.0)
    states = states_of(perf)
    for k in (20, 40):             # a tip jumps 6 cm toward the palm for one frame
        s = states[k]
        s.fingertips = dict(s.fingertips)
        s.fingertips["ring"] = s.fingertips["ring"] + np.array([0.0, -0.04, 0.045])
    assert play(perf, states=states) == []


def test_left_hand():
    left = HandModel(HandShape(hand="left"))
    events = [FlexEvent(0.5 + i, f, 0.85 if f == "thumb" else 0.5, 0.2) for i, f in enumerate(FINGERS)]
    assert [n.finger for n in play(Performance(events, duration=6.0), model=left)] == list(FINGERS)


def test_fifteen_frames_per_second():
    events = [FlexEvent(0.5 + i, f, 0.85 if f == "thumb" else 0.55, 0.2) for i, f in enumerate(FINGERS)]
    assert [n.finger for n in play(Performance(events, duration=6.0), every=2)] == list(FINGERS)


def test_missing_tips_and_a_lost_hand():
    perf = Performance([FlexEvent(1.0, "index", 0.55, 0.2)], duration=2.0)
    states = states_of(perf)
    for s in states:               # the detector loses the index tip: the model's is used
        s.fingertips = {**s.fingertips, "index": None}
    for k in range(10, 15):        # and the hand for a moment
        states[k] = SimpleNamespace(hand_found=False, pose=None, fingertips={}, model_fingertips={})
    assert [n.finger for n in play(perf, states=states)] == ["index"]
    obs = observe(0.0, states[0], "detected")
    assert np.isnan(obs.tips[1]).all() and np.isfinite(obs.tips[2]).all()
    assert observe(0.0, states[10]) is None


def test_melody_plays_its_notes():
    perf = melody()
    notes = play(perf)
    sc = score("melody", perf.expected, notes)
    assert sc.precision == 1.0 and sc.recall == 1.0


def test_score_matches_notes_one_to_one():
    events = [FlexEvent(1.0, "index"), FlexEvent(2.0, "ring")]
    notes = [Note("index", 1, 1.1, 0.5, 0.05), Note("index", 1, 1.2, 0.5, 0.05),
             Note("pinky", 4, 2.1, 0.5, 0.05)]
    sc = score("x", events, notes)
    assert (sc.matched, sc.precision, sc.recall) == (1, 1 / 3, 0.5)
    assert sc.delays_s == [pytest.approx(0.1)]
    assert [m[1] for m in sc.missed] == ["ring"]


def test_benchmark_performances_expect_notes_only_from_fast_flexions():
    perfs = benchmark_performances()
    assert [p.name for p in perfs] == ["single", "pairs", "still"]
    assert len(perfs[0].expected) == 20 and len(perfs[1].expected) == 16
    assert perfs[2].expected == [] and perfs[2].moves
    assert all(e.duration <= 0.25 for p in perfs[:2] for e in p.expected)


def test_bench_cli_truth_only(tmp_path):
    out = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, "-m", "app.gestures", "bench", "--truth-only", "--json", out],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    report = json.loads(out.read_text())
    assert report["truth"]["precision"] == 1.0 and report["truth"]["recall"] == 1.0
    assert "| ground truth | all |" in res.stdout
    assert set(report["rules"]) == {"distance", "speed", "peak"} and report["default_rule"] == "speed"
    assert report["truth"] == report["rules"]["speed"]["truth"]
    timing = report["truth"]["delay_ms"]
    assert 60 < timing["start"]["median"] < 150 and -30 < timing["peak"]["median"] < 40
    assert 0 < timing["peak"]["sd"] < 15
    assert "| ground truth | speed (default) |" in res.stdout and "delay from peak speed" in res.stdout


@pytest.mark.parametrize("rule", ["distance", "speed", "peak"])
def test_every_firing_rule_plays_each_finger_once(rule):
    events = [FlexEvent(0.5 + i, f, 0.85 if f == "thumb" else 0.5, 0.2) for i, f in enumerate(FINGERS)]
    notes = play(Performance(events, duration=6.0), config=GestureConfig(fire_on=rule))
    assert [n.finger for n in notes] == list(FINGERS)
    assert all(-0.05 < n.t - e.peak_speed_t < 0.07 for n, e in zip(notes, events))


def test_the_speed_rule_plays_a_fast_flexion_sooner_and_a_slow_one_not_at_all():
    fast = Performance([FlexEvent(0.5, "index", 0.6, 0.25)], duration=1.5)
    by_distance = play(fast, config=GestureConfig(fire_on="distance"))
    by_speed = play(fast, config=GestureConfig(fire_on="speed"))
    assert len(by_distance) == len(by_speed) == 1 and by_speed[0].t < by_distance[0].t
    slow = Performance([FlexEvent(0.5, "index", 0.6, 1.2, fires=False)], duration=2.5)
    assert play(slow, config=GestureConfig(fire_on="speed")) == []
    with pytest.raises(ValueError, match="fire_on must be one of distance, speed, peak"):
        GestureRecognizer(GestureConfig(fire_on="loudness"))


def test_a_note_is_released_when_its_finger_rearms_or_the_hand_is_lost():
    perf = Performance([FlexEvent(0.5, "ring", 0.5, 0.2, hold=0.2, release=0.3),
                        FlexEvent(1.5, "index", 0.5, 0.2, hold=1.0)], duration=2.5)
    rec = GestureRecognizer(GestureConfig(), MODEL)
    fired, released = [], []
    states = states_of(perf)
    for i, st in enumerate(states[:60]):
        fired += [(n.index, i) for n in rec.update(observe(i / FPS, st))]
        released += [(k, i) for k in rec.released]
    rec.update(None)                                   # the hand is lost while the index is bent
    released += [(k, "lost") for k in rec.released]
    assert [k for k, _ in fired] == [3, 1]
    assert [k for k, _ in released] == [3, 1] and released[-1][1] == "lost"
    assert fired[0][1] < released[0][1] < fired[1][1]


def test_a_calibration_moves_each_fingers_open_level_and_threshold():
    perf = Performance([FlexEvent(0.5, "middle", 0.13, 0.12)], duration=1.5)   # ~3 cm, quickly
    assert play(perf, config=GestureConfig(fire_on="distance")) == []
    rec = GestureRecognizer(GestureConfig(fire_on="distance"), MODEL)
    rec.set_calibration(np.full(5, 0.005), np.full(5, 0.02))
    notes = [n for i, st in enumerate(states_of(perf)) for n in rec.update(observe(i / FPS, st))]
    assert [n.finger for n in notes] == ["middle"]
    with pytest.raises(ValueError, match="five finite open levels and five positive thresholds"):
        rec.set_calibration(np.zeros(5), np.zeros(5))


def test_bench_cli_refuses_a_scale_out_of_range():
    res = subprocess.run([sys.executable, "-m", "app.gestures", "bench", "--truth-only", "--scale", "9"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--scale 9" in res.stderr and len(res.stderr.strip().splitlines()) == 1
