"""Measure a depth camera's holes, edges and noise around the hand, real against synthetic.

    .venv/bin/python scripts/measure_noise.py                      # the two real SR305 recordings
    .venv/bin/python scripts/measure_noise.py assets/real/sr305-gestures --noise sr305 --markdown
    .venv/bin/python scripts/measure_noise.py REC --synthetic out/my-synthetic-recording

For each real recording (palm centres from its ``annotations.json``, else its ``gt.jsonl``,
else the tracker's detector) and for a synthetic one made with the noise model, the script
prints the statistics of :mod:`tracker.noise_stats` side by side. Without ``--synthetic``, the
synthetic frames are rendered here with the model's camera: the open hand of the ``rotation``
sequence and the ``grasp``, every few frames, the palm at the real frames' median palm depth
in front of a wall at their median background depth (a body, in the real frames), so the
geometry of shadows and edges is like theirs. (A recording of ``synth --noise sr305`` has its
wall at 2 m, beyond the SR305's range, so it has no background to measure edges against.)
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from tracker.camera import project  # noqa: E402
from tracker.io import RecordingError, RecordingReader  # noqa: E402
from tracker.noise import MODELS, noise_model  # noqa: E402
from tracker.noise_stats import frame_stats, summarize  # noqa: E402

REAL = [ROOT / "assets" / "real" / "sr305-open-hand", ROOT / "assets" / "real" / "sr305-gestures"]

ROWS = [  # (key, label, format)
    ("frames", "frames", "{:d}"),
    ("edge_samples", "hand edge pixels facing a background", "{:d}"),
    ("shadow_side", "side of the wider band (shadow)", "{}"),
    ("gap_right_px", "band without reading, right, px (q25/med/q75)", "q"),
    ("gap_left_px", "band without reading, left, px", "q"),
    ("gap_vertical_px", "band without reading, up and down, px", "q"),
    ("baseline_mm", "projector baseline from the band, mm", "{:.1f}"),
    ("z_hand_mm", "hand depth at the edges, median mm", "{:.0f}"),
    ("z_bg_mm", "background depth behind them, median mm", "{:.0f}"),
    ("interior_holes_pct", "holes inside the hand, % of pixels", "{:.2f}"),
    ("hole_blobs_per_10k", "hole blobs per 10 000 hand pixels", "{:.2f}"),
    ("palm_residual_3x3_mm", "palm plane-fit residual 3 x 3, mm", "{:.3f}"),
    ("palm_residual_5x5_mm", "palm plane-fit residual 5 x 5, mm", "{:.3f}"),
    ("palm_residual_9x9_mm", "palm plane-fit residual 9 x 9, mm", "{:.3f}"),
    ("palm_depth_mm", "palm depth, median mm", "{:.0f}"),
    ("depth_unit_mm", "depth unit, mm", "{:g}"),
]


def palm_pixels(rec: RecordingReader) -> list:
    """The palm centre's pixel of every frame: annotations, else ground truth, else detected."""
    ann = rec.path / "annotations.json"
    if ann.is_file():
        frames = json.loads(ann.read_text())["frames"]
        return [frames[str(i)]["palm_center"] if str(i) in frames else None for i in range(len(rec))]
    gt = rec.ground_truth()
    if gt is not None:
        return [project(np.asarray(g["palm_center"]), rec.intrinsics) for g in gt]
    from tracker.detect import HandDetector

    det = HandDetector(rec.intrinsics)
    out = []
    for i in range(len(rec)):
        d = det.detect(rec.depth_mm(i))
        out.append(project(d.palm_center, rec.intrinsics) if d.found else None)
    return out


def measure_recording(path: Path) -> dict:
    rec = RecordingReader(path)
    stats = [frame_stats(rec.depth_mm(i), rec.intrinsics, px)
             for i, px in enumerate(palm_pixels(rec)) if px is not None]
    if not stats:
        raise ValueError(f"{path}: no frame with a palm centre to measure around")
    return {**summarize(stats), "depth_unit_mm": rec.meta.depth_unit_mm}


def measure_synthetic(noise: str, palm_depth_mm: float, background_mm: float, frames: int,
                      seed: int = 0) -> dict:
    """Render ``frames`` frames with the noise model and measure them (see the module doc)."""
    from tracker.model import HandModel
    from tracker.render import Renderer
    from tracker.synth import sequence_poses

    model = noise_model(noise)
    K = model.camera
    center = (0.0, 0.0, -palm_depth_mm * 1e-3)
    poses = []
    for name in ("rotation", "grasp"):
        seq = sequence_poses(name, seed=seed, palm_center=center)
        k = max(1, len(seq) // (frames - frames // 2 if name == "rotation" else frames // 2))
        poses += seq[::k][:frames - frames // 2 if name == "rotation" else frames // 2]
    rng = np.random.default_rng(seed)
    stats = []
    with Renderer(K, HandModel(), background_mm=background_mm) as scene:
        for p in poses:
            depth = model.apply(scene.render(p, with_points=False).depth_mm, rng)
            stats.append(frame_stats(depth, K, project(p.palm_center, K)))
    return {**summarize(stats), "depth_unit_mm": model.depth_unit_mm}


def _cell(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if fmt == "q":
        return " / ".join(f"{x:.1f}" for x in value)
    return fmt.format(value)


def print_table(columns: list[tuple[str, dict]], markdown: bool) -> None:
    if markdown:
        print("| | " + " | ".join(n for n, _ in columns) + " |")
        print("| --- |" + " --- |" * len(columns))
        for key, label, fmt in ROWS:
            print(f"| {label} | " + " | ".join(_cell(c.get(key), fmt) for _, c in columns) + " |")
        return
    width = max(22, *(len(n) + 2 for n, _ in columns))
    print(f"{'':<48}" + "".join(f"{n:>{width}}" for n, _ in columns))
    for key, label, fmt in ROWS:
        print(f"{label:<48}" + "".join(f"{_cell(c.get(key), fmt):>{width}}" for _, c in columns))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="scripts/measure_noise.py", description=__doc__.split("\n\n")[0])
    p.add_argument("real", nargs="*", type=Path, help="real recordings (default: the two SR305 ones)")
    p.add_argument("--noise", choices=sorted(MODELS), default="sr305", help="model of the synthetic column")
    p.add_argument("--synthetic", type=Path, help="measure this recording as the synthetic column")
    p.add_argument("--frames", type=int, default=24, help="synthetic frames to render (default 24)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.add_argument("--json", type=Path, help="also write every statistic as JSON")
    args = p.parse_args(argv)
    if args.frames < 2:
        p.exit(2, f"{p.prog}: error: --frames must be at least 2\n")
    try:
        columns = [(path.name, measure_recording(path)) for path in (args.real or REAL)]
        if args.synthetic:
            columns.append((f"{args.synthetic.name} (synthetic)", measure_recording(args.synthetic)))
        else:
            palm = float(np.median([c["palm_depth_mm"] for _, c in columns]))
            bg = [c["z_bg_mm"] for _, c in columns if c["z_bg_mm"] is not None]
            bg = float(np.median(bg)) if bg else 850.0
            columns.append((f"synthetic {args.noise}",
                            measure_synthetic(args.noise, palm, bg, args.frames, args.seed)))
    except (RecordingError, ValueError, OSError) as e:
        p.exit(1, f"{p.prog}: error: {e}\n")
    print_table(columns, args.markdown)
    if args.json:
        args.json.write_text(json.dumps(dict(columns), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
