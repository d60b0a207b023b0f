"""The variation benchmark: ``python -m tracker bench variation``.

The nominal benchmark (:mod:`tracker.bench_tracker`) renders one adult right hand, a rigid
wrist, tilts within the paper's eq. (1) and one camera. Here the six sequences' motions are
crossed with what it leaves out (issue 12): hand scale 0.8 to 1.2, finger lengths drawn within
+-8 %, the left hand, a bending wrist, palm tilts to +-40 deg, each camera noise model
(:mod:`tracker.noise`), and hands of another build than the model's (fingers 20 % thicker or
15 % thinner, the palm 12 % wider or 10 % narrower: the default shape estimate fits the size
and finger lengths only). Not the full cross product: each variation is applied to two or three
sequences (:data:`CELLS`), and every sequence has a nominal cell (Kinect noise, the model's
right hand) to compare with, over the same frames. A fresh default
:class:`~tracker.pipeline.Tracker` (shape estimation on, never told the true shape) tracks each
cell from frame 0.

Per cell: the local pose error over the paper's 21 angles, the wrist angles' error, the share
of frames with the global rotation within 3 deg on every axis, the visible fingertips found
within 20 mm, the label-free fit share (:mod:`tracker.fit`, measured on the camera's frames as
``eval`` does) and the estimated against the true shape: the scale's and the finger lengths'
errors from 1 s (30 frames) of tracking on, median over frames.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .model import FINGERS, HandShape, Pose, load_table

#: frames from which the shape estimate is scored (1 s at 30 fps)
SHAPE_AFTER = 30
#: tilt amplitude of the ``tilt`` cells (deg), and the wrist bends' share of the table's range
TILT_DEG = 40.0
WRIST_SHARE = 0.6
FINGER_SPREAD = 0.08


@dataclass(frozen=True)
class Cell:
    """One variation applied to one sequence's motion."""

    sequence: str
    kind: str                      # nominal, scale, fingers, left, wrist, tilt, noise, build
    scale: float = 1.0
    hand: str = "right"
    noise: str = "kinect"
    seed: int = 0                  # of the finger factors
    finger_radii: float = 1.0      # the build (synth.built_table)
    palm_width: float = 1.0

    @property
    def label(self) -> str:
        return {"nominal": "nominal", "scale": f"scale {self.scale:g}", "fingers": f"fingers +-8% #{self.seed}",
                "left": "left hand", "wrist": "wrist bends", "tilt": f"tilt +-{TILT_DEG:g}",
                "noise": f"noise {self.noise}", "build": self._build_label}[self.kind]

    @property
    def _build_label(self) -> str:
        out = []
        if self.finger_radii != 1.0:
            out.append(f"fingers {'thick' if self.finger_radii > 1 else 'thin'} {self.finger_radii - 1:+.0%}")
        if self.palm_width != 1.0:
            out.append(f"palm {'wide' if self.palm_width > 1 else 'narrow'} {self.palm_width - 1:+.0%}")
        return ", ".join(out) or "build"

    @property
    def table(self):
        """The assets table of the cell's true hand (None: the model's own)."""
        if self.finger_radii == 1.0 and self.palm_width == 1.0:
            return None
        from .synth import built_table

        return built_table(self.finger_radii, self.palm_width)

    @property
    def shape(self) -> HandShape:
        """The true hand of the cell."""
        if self.kind != "fingers":
            return HandShape(scale=self.scale, hand=self.hand)
        k = np.random.default_rng(1000 + self.seed).uniform(-FINGER_SPREAD, FINGER_SPREAD, len(FINGERS))
        return HandShape(scale=self.scale, hand=self.hand,
                         finger_scale=tuple((f, float(1.0 + x)) for f, x in zip(FINGERS, k)))

    def poses(self, frames: int | None = None) -> list[Pose]:
        """The sequence's poses with this cell's wrist bends or tilts added."""
        from .synth import FPS, sequence_poses

        poses = [p.copy() for p in sequence_poses(self.sequence)[:frames]]
        t = np.arange(len(poses)) / FPS
        if self.kind == "wrist":
            table = load_table()
            idx = [table.angle_names.index(n) for n in ("wrist_flex", "wrist_dev")]
            lo, hi = np.radians(table.lower_deg[idx]), np.radians(table.upper_deg[idx])
            mid, amp = (lo + hi) / 2, WRIST_SHARE * (hi - lo) / 2
            bend = mid + amp * np.stack([np.sin(2 * np.pi * t / 3.1), np.sin(2 * np.pi * t / 2.3 + 1.0)], 1)
            for p, b in zip(poses, bend):
                p.angles[idx] = b
        elif self.kind == "tilt":
            tilt = np.radians(TILT_DEG) * np.stack([np.sin(2 * np.pi * t / 4.0),
                                                    np.sin(2 * np.pi * t / 5.3 + 0.8)], 1)
            for p, r in zip(poses, tilt):
                p.rotation[:2] += r
        return poses


def _cells() -> tuple[Cell, ...]:
    from .synth import SEQUENCES

    c = [Cell(s, "nominal") for s in SEQUENCES]
    for scale, seqs in ((0.8, ("single-finger", "grasp")), (0.9, ("abduction", "grasp-rotation")),
                        (1.1, ("two-finger", "rotation")), (1.2, ("single-finger", "grasp"))):
        c += [Cell(s, "scale", scale=scale) for s in seqs]
    c += [Cell(s, "fingers", seed=i) for i, s in enumerate(("single-finger", "two-finger", "grasp"))]
    c += [Cell(s, "left", hand="left") for s in ("abduction", "single-finger", "grasp-rotation")]
    c += [Cell(s, "wrist") for s in ("single-finger", "grasp", "rotation")]
    c += [Cell(s, "tilt") for s in ("abduction", "two-finger", "grasp-rotation")]
    for noise in ("tof", "sr305"):
        c += [Cell(s, "noise", noise=noise) for s in ("single-finger", "grasp", "rotation")]
    for build, seqs in (({"finger_radii": 1.2}, ("single-finger", "grasp")),
                        ({"finger_radii": 0.85}, ("two-finger", "grasp")),
                        ({"palm_width": 1.12}, ("abduction", "grasp-rotation")),
                        ({"palm_width": 0.9}, ("single-finger", "rotation"))):
        c += [Cell(s, "build", **build) for s in seqs]
    return tuple(c)


CELLS = _cells()
#: ``--quick``: one cell of each kind, and the nominal cells they are compared with
QUICK = tuple(c for c in CELLS if c in (
    Cell("single-finger", "nominal"), Cell("grasp", "nominal"), Cell("single-finger", "scale", scale=0.8),
    Cell("grasp", "scale", scale=1.2), Cell("single-finger", "fingers", seed=0),
    Cell("single-finger", "left", hand="left"), Cell("grasp", "wrist"), Cell("grasp-rotation", "tilt"),
    Cell("grasp-rotation", "nominal"), Cell("single-finger", "noise", noise="tof"),
    Cell("single-finger", "noise", noise="sr305"), Cell("grasp", "build", finger_radii=0.85)))
QUICK_FRAMES = 45


@dataclass
class CellRun:
    """What tracking one cell gave: the metrics row and the per-frame curves."""

    row: dict
    local_deg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scale: np.ndarray = field(default_factory=lambda: np.zeros(0))


def shape_errors(estimates: list[HandShape | None], truth: HandShape, after: int = SHAPE_AFTER) -> dict:
    """Relative errors (%) of the estimated scale and finger lengths (scale x factor), median
    over the frames from ``after`` on; ``None`` when the cell is shorter."""
    est = [s for s in estimates[after:] if s is not None]
    if not est:
        return {"scale_error_pct": None, "finger_error_pct": None, "worst_finger_error_pct": None}
    s = np.array([e.scale for e in est])
    lengths = np.array([[e.length_factor(f) for f in FINGERS] for e in est])
    true_len = np.array([truth.length_factor(f) for f in FINGERS])
    per_finger = np.median(np.abs(lengths / true_len - 1.0), axis=0) * 100.0
    return {"scale_error_pct": float(np.median(np.abs(s / truth.scale - 1.0)) * 100.0),
            "finger_error_pct": float(np.median(per_finger)),
            "worst_finger_error_pct": float(per_finger.max())}


def run_cell(cell: Cell, frames: int | None = None, progress=None) -> CellRun:
    """Render ``cell`` at its noise model's camera and track it with a fresh default Tracker."""
    from .evaluate import frame_errors, summarize
    from .fit import FitMeasure, segment_hand
    from .model import HandModel
    from .noise import noise_model
    from .pipeline import Tracker
    from .render import Renderer
    from .synth import BACKGROUND_MM, FPS, ground_truth

    sensor = noise_model(cell.noise)
    K = sensor.camera
    truth_shape = cell.shape
    model = HandModel(truth_shape, cell.table)
    poses = cell.poses(frames)
    rng = np.random.default_rng(1)
    per, fits, shapes, wall = [], [], [], []
    measures: dict = {}
    with Renderer(K, model, background_mm=BACKGROUND_MM) as scene, Tracker(K, hand=cell.hand) as tracker:
        it = range(len(poses))
        for i in (progress(it, f"{cell.sequence}: {cell.label}") if progress else it):
            r = scene.render(poses[i], with_points=False)
            depth = sensor.apply(r.depth_mm, rng)
            t0 = time.perf_counter()
            state = tracker.update(depth, t=i / FPS)
            wall.append((time.perf_counter() - t0) * 1e3)
            line = state.to_json()
            per.append(frame_errors(line, ground_truth(i, i / FPS, poses[i], model, r, K)))
            shapes.append(state.shape if state.hand_found else None)
            ok = False
            if state.hand_found:      # the label-free fit on the camera's frame (as eval does)
                est = replace(state.shape, hand=cell.hand)
                fm = measures.setdefault(est, FitMeasure(HandModel(est)))
                ok = fm.measure(state.pose, segment_hand(depth, K), K).ok
            fits.append(ok)
    res = summarize(per, len(poses))
    final = next((s for s in reversed(shapes) if s is not None), None)
    row = {"sequence": cell.sequence, "kind": cell.kind, "label": cell.label, "noise": cell.noise,
           "hand": cell.hand, "camera": [K.width, K.height], **res,
           "fit_pct": 100.0 * float(np.mean(fits)) if fits else 0.0,
           "true_shape": truth_shape.to_json(),
           "estimated_shape": final.to_json() if final is not None else None,
           **shape_errors(shapes, truth_shape),
           "ms_per_frame": float(np.median(wall)) if wall else None}
    local = np.array([np.nan if e is None else e["local_deg"] for e in per])
    scale = np.array([np.nan if s is None else s.scale for s in shapes])
    return CellRun(row, local, scale)


def run_cells(cells, frames: int | None = None, progress=None) -> list[CellRun]:
    """:func:`run_cell` for each cell, with trimesh's warnings held back (its sampler warns on
    every new hand shape)."""
    quiet = logging.getLogger("trimesh")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        return [run_cell(c, frames, progress) for c in cells]
    finally:
        quiet.setLevel(level)


def bench_variation(frames: int | None = None, quick: bool = False, sequences=None,
                    plots: str | None = None, progress=None) -> dict:
    """Track every cell (``quick``: :data:`QUICK`, 45 frames) and compare with the nominal."""
    from .bench import _machine
    from .bench_tracker import PAPER_LOCAL_DEG
    from .synth import SEQUENCES

    if frames is not None and frames < 2:
        raise ValueError(f"--frames must be at least 2, got {frames}")
    frames = frames or (QUICK_FRAMES if quick else 150)
    cells = [c for c in (QUICK if quick else CELLS) if not sequences or c.sequence in sequences]
    if not cells:
        raise ValueError("no cell of the variation benchmark uses the sequences asked for")
    t0 = time.perf_counter()
    runs = run_cells(cells, frames, progress)
    nominal = {r.row["sequence"]: r.row for r in runs if r.row["kind"] == "nominal"}
    for r in runs:
        nom = nominal.get(r.row["sequence"])
        k = SEQUENCES.index(r.row["sequence"])
        r.row["paper_local_deg"] = PAPER_LOCAL_DEG[k]
        r.row["nominal_local_deg"] = nom.get("local_pose_error_deg") if nom else None
        e, n = r.row.get("local_pose_error_deg"), r.row["nominal_local_deg"]
        r.row["vs_nominal"] = e / n if e is not None and n else None
    res = {"benchmark": "variation", "frames": frames, "quick": quick, "rows": [r.row for r in runs],
           "minutes": (time.perf_counter() - t0) / 60.0, "machine": _machine()}
    if plots:
        _plots(Path(plots), runs)
    return res


def _plots(folder: Path, runs: list[CellRun]) -> None:
    from . import viz

    folder.mkdir(parents=True, exist_ok=True)
    rows = [r.row for r in runs]
    names = [f"{r['sequence']} {r['label']}" for r in rows]
    viz.save_png(folder / "variation_local_error.png", viz.bar_plot(
        names, {"this cell": [r.get("local_pose_error_deg", np.nan) for r in rows],
                "nominal hand": [r.get("nominal_local_deg") or np.nan for r in rows],
                "paper": [r["paper_local_deg"] for r in rows]},
        "local pose error per cell (21 finger angles)", "degrees"))
    viz.save_png(folder / "variation_tips_fit.png", viz.bar_plot(
        names, {"tips found %": [r.get("fingertips_found_pct", np.nan) for r in rows],
                "fit %": [r["fit_pct"] for r in rows],
                "global within 3 deg %": [r.get("global_within_3deg_pct", np.nan) for r in rows]},
        "fingertips found (20 mm), label-free fit, global rotation within 3 deg", "%"))
    tiles = [viz.line_plot({"scale error %": 100.0 * np.abs(r.scale / r.row["true_shape"]["scale"] - 1.0)},
                           f"{r.row['sequence']} {r.row['label']}: estimated hand scale", "% off the truth",
                           hline=3.0, hline_label="3 %")
             for r in runs if r.row["kind"] in ("scale", "fingers", "left")]
    if tiles:
        viz.save_png(folder / "variation_scale.png", viz.grid(tiles, columns=2))
    tiles = [viz.line_plot({"this cell": r.local_deg}, f"{r.row['sequence']} {r.row['label']}: local pose error",
                           "degrees", hline=r.row["paper_local_deg"], hline_label="paper") for r in runs]
    viz.save_png(folder / "variation_local_curves.png", viz.grid(tiles, columns=3))


def print_variation(res: dict) -> None:
    def f(x, fmt="{:.2f}"):
        return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)

    print(f"variation benchmark: {len(res['rows'])} cells of {res['frames']} frames, a fresh tracker "
          f"from frame 0 (shape estimated, never told), {res['minutes']:.1f} min")
    head = (f"  {'sequence':<15}{'variation':<18}{'local':>7}{'nominal':>8}{'paper':>7}{'x nom':>7}"
            f"{'wrist':>7}{'glob<3':>7}{'tips':>7}{'fit':>7}{'scale true/est':>16}{'err%':>6}"
            f"{'fingers err% med/max':>22}")
    print(head)
    print(f"  {'':<33}{'deg':>7}{'deg':>8}{'deg':>7}{'':>7}{'deg':>7}{'%':>7}{'%':>7}{'%':>7}")
    for r in res["rows"]:
        est = r["estimated_shape"]
        wrist = r.get("wrist_error_deg")
        print(f"  {r['sequence']:<15}{r['label']:<18}{f(r.get('local_pose_error_deg')):>7}"
              f"{f(r['nominal_local_deg']):>8}{f(r['paper_local_deg']):>7}{f(r['vs_nominal']):>7}"
              f"{f(float(np.mean(wrist)) if wrist else None, '{:.1f}'):>7}"
              f"{f(r.get('global_within_3deg_pct'), '{:.0f}'):>7}{f(r.get('fingertips_found_pct'), '{:.0f}'):>7}"
              f"{f(r['fit_pct'], '{:.0f}'):>7}"
              f"{r['true_shape']['scale']:>8.2f}/{f(est['scale'] if est else None, '{:.3f}'):<7}"
              f"{f(r['scale_error_pct'], '{:.1f}'):>6}"
              f"{f(r['finger_error_pct'], '{:.1f}') + ' / ' + f(r['worst_finger_error_pct'], '{:.1f}'):>22}")
    print("  local: mean abs error over the paper's 21 finger angles; nominal: the model's right hand, "
          "Kinect noise, same sequence and frames; x nom: local / nominal; wrist: mean of the two "
          "wrist angles' errors; shape errors: median over frames from 1 s on")
