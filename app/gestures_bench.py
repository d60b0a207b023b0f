"""The gesture benchmark: ``python -m app.gestures bench [--json FILE]``.

Scripted performances (:func:`app.performance.benchmark_performances`) are rendered to depth
with Kinect-class noise, tracked by the real :class:`tracker.pipeline.Tracker`, and fed to the
:class:`~app.gestures.GestureRecognizer`. The notes are matched to the performance's known flex
events (same finger, within ``MATCH_WINDOW_S`` of the flexion's start): precision is the share
of notes that match an event, recall the share of events that got a note, and the delay runs
from the start of the flexion to the frame that fired the note. Slow flexions and whole-hand
moves are in the performances but expect no note. The same performances with the ground-truth
fingertips (no tracker) are scored too, as a reference for the recognizer alone.

Timing: each matched note's delay from the flexion's start and from its peak speed (half way
through the curl), their median and spread (standard deviation: the jitter), on the source's
clock; live, a note also waits for its frame to be tracked and recognized, which is timed per
frame. Every firing rule of :data:`app.gestures.FIRE_RULES` is scored on the same tracked
frames, so the rules are compared on equal terms.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

#: a note counts for an event if it comes this soon after the flexion's start (s)
MATCH_WINDOW_S = 0.45
#: and not more than this before it (the frame quantization)
MATCH_EARLY_S = 0.05
FPS = 30.0


@dataclass
class Score:
    """Matched notes and events of one or more performances."""

    events: int = 0
    notes: int = 0
    matched: int = 0
    delays_s: list = field(default_factory=list)        # from the flexion's start
    peak_delays_s: list = field(default_factory=list)   # from its peak speed (may be < 0)
    false_notes: list = field(default_factory=list)     # (performance, finger, t)
    missed: list = field(default_factory=list)          # (performance, finger, t)

    def add(self, other: "Score") -> None:
        self.events += other.events
        self.notes += other.notes
        self.matched += other.matched
        self.delays_s += other.delays_s
        self.peak_delays_s += other.peak_delays_s
        self.false_notes += other.false_notes
        self.missed += other.missed

    @property
    def precision(self) -> float:
        return self.matched / self.notes if self.notes else 1.0

    @property
    def recall(self) -> float:
        return self.matched / self.events if self.events else 1.0

    @property
    def median_delay_ms(self) -> float:
        return float(np.median(self.delays_s) * 1e3) if self.delays_s else float("nan")

    def timing_ms(self) -> dict:
        """Median, standard deviation (the jitter) and p90 of both delays (ms; None without notes)."""
        out = {}
        for key, values in (("start", self.delays_s), ("peak", self.peak_delays_s)):
            d = np.asarray(values) * 1e3
            out[key] = {"median": round(float(np.median(d)), 1), "sd": round(float(np.std(d)), 1),
                        "p90": round(float(np.percentile(d, 90)), 1)} if d.size else None
        return out

    def to_json(self) -> dict:
        d = np.asarray(self.delays_s) * 1e3
        return {"events": self.events, "notes": self.notes, "matched": self.matched,
                "precision": round(self.precision, 4), "recall": round(self.recall, 4),
                "median_delay_ms": round(self.median_delay_ms, 1),
                "p90_delay_ms": round(float(np.percentile(d, 90)), 1) if d.size else None,
                "delay_ms": self.timing_ms(),
                "false_notes": [list(x) for x in self.false_notes],
                "missed": [list(x) for x in self.missed]}


def score(name: str, expected, notes) -> Score:
    """Match ``notes`` to the ``expected`` FlexEvents one to one (earliest note first)."""
    s = Score(events=len(expected), notes=len(notes))
    used = set()
    for e in expected:
        best = None
        for k, n in enumerate(notes):
            if k in used or n.finger != e.finger:
                continue
            if e.t - MATCH_EARLY_S <= n.t <= e.t + MATCH_WINDOW_S:
                best = k
                break
        if best is None:
            s.missed.append((name, e.finger, round(e.t, 3)))
        else:
            used.add(best)
            s.matched += 1
            s.delays_s.append(max(notes[best].t - e.t, 0.0))
            s.peak_delays_s.append(notes[best].t - e.peak_speed_t)
    s.false_notes = [(name, n.finger, round(n.t, 3)) for k, n in enumerate(notes) if k not in used]
    return s


def truth_states(perf, model) -> list:
    """HandState-like objects holding the true pose and fingertips of every frame."""
    out = []
    for pose in perf.poses(FPS):
        tips = model.forward(pose).fingertips
        d = {f: tips[i] for i, f in enumerate(("thumb", "index", "middle", "ring", "pinky"))}
        out.append(SimpleNamespace(hand_found=True, pose=pose, fingertips=d, model_fingertips=d))
    return out


def tracked_states(perf, hand: str = "right", seed: int = 0, progress=None, shape=None):
    """Render ``perf`` with Kinect noise, played by the hand ``shape`` (default: the model's
    hand on side ``hand``), and run the real tracker, never told the shape; (states, tracker ms
    per frame)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from tracker.camera import Intrinsics
    from tracker.model import HandModel, HandShape
    from tracker.pipeline import Tracker
    from tracker.render import Renderer
    from tracker.synth import BACKGROUND_MM, KinectNoise

    K = Intrinsics.kinect_qvga()
    poses = perf.poses(FPS)
    rng = np.random.default_rng(seed)
    noise = KinectNoise()
    states, ms = [], []
    frames = range(len(poses))
    shape = shape or HandShape(hand=hand)
    with Renderer(K, HandModel(shape), background_mm=BACKGROUND_MM) as renderer, \
            Tracker(K, hand=shape.hand, fps=FPS) as tracker:
        for i in (progress(frames) if progress else frames):
            depth = noise.apply(renderer.render(poses[i], with_points=False).depth_mm, rng)
            t0 = time.perf_counter()
            st = tracker.update(depth, t=i / FPS)
            ms.append((time.perf_counter() - t0) * 1e3)
            st.labels = st.points = st.detection = st.tips = None      # keep memory small
            states.append(st)
    return states, ms


def recognize(states, config=None, model=None, timing: list | None = None) -> list:
    """Run a fresh recognizer over a performance's states (frame i at t = i / FPS); with
    ``timing``, append each frame's recognition time (ms) to it."""
    from .config import GestureConfig
    from .gestures import GestureRecognizer, observe

    config = config or GestureConfig()
    rec = GestureRecognizer(config, model)
    notes = []
    for i, st in enumerate(states):
        t0 = time.perf_counter()
        notes += rec.update(observe(i / FPS, st, config.tip_source))
        if timing is not None:
            timing.append((time.perf_counter() - t0) * 1e3)
    return notes


def run(performances=None, with_tracker: bool = True, progress=None, shape=None) -> dict:
    """Score every performance with every firing rule; returns the JSON report.

    ``report["truth"]`` and ``report["tracker"]`` hold the default rule's scores
    (``GestureConfig.fire_on``), ``report["rules"][rule]`` every rule's. ``shape`` is the
    playing hand (a ``tracker.model.HandShape``: size, finger lengths, side; default the
    model's right hand); the tracker is never told it.
    """
    from tracker.model import HandModel, HandShape

    from .config import GestureConfig
    from .gestures import FIRE_RULES
    from .performance import benchmark_performances

    performances = performances or benchmark_performances()
    shape = shape or HandShape()
    model = HandModel(shape)
    default = GestureConfig().fire_on
    configs = {rule: replace(GestureConfig(), fire_on=rule) for rule in FIRE_RULES}
    report = {"fps": FPS, "match_window_s": MATCH_WINDOW_S, "default_rule": default,
              "hand": shape.to_json() | {"side": shape.hand},
              "performances": {}, "rules": {}}
    kinds = ("truth", "tracker") if with_tracker else ("truth",)
    totals = {(k, r): Score() for k in kinds for r in FIRE_RULES}
    tracker_ms, recognize_ms = [], []
    for perf in performances:
        entry = {"frames": int(round(perf.duration * FPS)), "expected_notes": len(perf.expected)}
        states = {"truth": truth_states(perf, model)}
        if with_tracker:
            states["tracker"], ms = tracked_states(perf, progress=progress, shape=shape)
            tracker_ms += ms
            entry["hand_found"] = round(float(np.mean([s.hand_found for s in states["tracker"]])), 4)
        for kind in kinds:
            for rule, config in configs.items():
                timing = recognize_ms if (kind, rule) == ("tracker", default) else None
                sc = score(perf.name, perf.expected, recognize(states[kind], config, model, timing))
                totals[kind, rule].add(sc)
                if rule == default:
                    entry[kind] = sc.to_json()
        report["performances"][perf.name] = entry
    for rule in FIRE_RULES:
        report["rules"][rule] = {kind: totals[kind, rule].to_json() for kind in kinds}
    report.update(report["rules"][default])
    if with_tracker:
        report["tracker_ms_median"] = round(float(np.median(tracker_ms)), 1)
        live = np.asarray(tracker_ms) + np.asarray(recognize_ms)
        # a live note also waits for its frame to be tracked and recognized
        report["frame_ms"] = {"median": round(float(np.median(live)), 1),
                              "sd": round(float(np.std(live)), 1),
                              "p90": round(float(np.percentile(live, 90)), 1)}
        report["tracker"]["median_delay_live_ms"] = round(
            report["tracker"]["median_delay_ms"] + report["frame_ms"]["median"], 1)
    return report


def _ms(x) -> str:
    return "-" if x is None or x != x else f"{x:.0f} ms"


def _table(report: dict) -> str:
    """The scores of the default rule per performance, then the timing of every rule."""
    rows = ["| fingertips | performance | events | notes | precision | recall | median delay |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    for kind in ("tracker", "truth"):
        if kind not in report:
            continue
        for name, e in list(report["performances"].items()) + [("all", {kind: report[kind]})]:
            s = e[kind]
            label = "real tracker" if kind == "tracker" else "ground truth"
            rows.append(f"| {label} | {name} | {s['events']} | {s['notes']} | "
                        f"{100 * s['precision']:.1f} % | {100 * s['recall']:.1f} % | "
                        f"{_ms(s['median_delay_ms'])} |")
    rows += ["", "| fingertips | fires on | precision | recall | delay from start, median (sd) "
             "| delay from peak speed, median (sd) | p90 from peak |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for kind in ("tracker", "truth"):
        for rule, by_kind in report["rules"].items():
            if kind not in by_kind:
                continue
            s = by_kind[kind]
            label = "real tracker" if kind == "tracker" else "ground truth"
            mark = " (default)" if rule == report["default_rule"] else ""
            st, pk = s["delay_ms"]["start"], s["delay_ms"]["peak"]
            rows.append(f"| {label} | {rule}{mark} | {100 * s['precision']:.1f} % | {100 * s['recall']:.1f} % | "
                        + (f"{st['median']:.0f} ({st['sd']:.0f}) ms | {pk['median']:.0f} ({pk['sd']:.0f}) ms | "
                           f"{pk['p90']:.0f} ms |" if st else "- | - | - |"))
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m app.gestures",
        description="Gesture benchmark: scripted performances through the real tracker.")
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("bench", help="render, track and recognize the scripted performances "
                                     "(2 to 4 minutes on 2 cores)")
    b.add_argument("--json", metavar="FILE", help="also write the full report as JSON")
    b.add_argument("--truth-only", action="store_true",
                   help="only the ground-truth fingertips (seconds; no tracker)")
    b.add_argument("--scale", type=float, default=1.0,
                   help="the playing hand's size (1 = the model's adult hand; the tracker is not told)")
    b.add_argument("--hand", choices=("right", "left"), default="right", help="the playing hand's side")
    args = parser.parse_args(argv)
    if not 0.5 <= args.scale <= 1.5:
        print(f"python -m app.gestures bench: error: --scale {args.scale:g}: give a hand size "
              "between 0.5 and 1.5", file=sys.stderr)
        return 2
    from tracker.model import HandShape

    from tqdm import tqdm

    t0 = time.time()
    report = run(with_tracker=not args.truth_only, shape=HandShape(scale=args.scale, hand=args.hand),
                 progress=lambda it: tqdm(it, desc="tracking", unit="frame", leave=False, disable=None))
    report["seconds"] = round(time.time() - t0, 1)
    print(_table(report))
    if "tracker" in report:
        r = report["tracker"]
        f = report["frame_ms"]
        print(f"\n{args.hand} hand, scale {args.scale:g}; real tracker, fires on {report['default_rule']}: precision {100 * r['precision']:.1f} %, "
              f"recall {100 * r['recall']:.1f} %, median delay {r['median_delay_ms']:.0f} ms from the "
              f"flexion's start; live, each frame also takes {f['median']:.0f} ms (sd {f['sd']:.0f}, "
              f"p90 {f['p90']:.0f}) to track and recognize; {report['seconds']:.0f} s")
        for what in ("false_notes", "missed"):
            if r[what]:
                print(f"{what.replace('_', ' ')}: " + ", ".join(f"{p} {f} @{t:.2f}s" for p, f, t in r[what]))
    if args.json:
        try:
            Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
        except OSError as e:
            print(f"python -m app.gestures bench: error: {args.json}: cannot write ({e.strerror})",
                  file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
