"""Command line of the hand tracker: ``python -m tracker COMMAND ...`` (see ``--help``).

Every error is one line on stderr and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

CLI_ERRORS = (ValueError, OSError)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _progress(desc: str):
    from tqdm import tqdm

    return lambda it: tqdm(it, desc=desc, unit="frame", leave=False, disable=None)


def cmd_synth(args: argparse.Namespace) -> int:
    from .model import HandShape
    from .synth import read_poses, render_sequence, sequence_poses

    shape = HandShape(scale=args.scale, hand=args.hand)
    if args.poses:
        poses, name = read_poses(args.poses), Path(args.poses).name
    else:
        poses, name = sequence_poses(args.sequence, seed=args.seed), args.sequence
    out = render_sequence(poses, args.out, shape=shape, noise=args.noise, seed=args.seed,
                          overwrite=args.overwrite, extra_meta={"sequence": name},
                          progress=_progress(f"synth {name}"))
    print(f"wrote {len(poses)} frames of {name} ({args.hand} hand, noise {args.noise}) to {out}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    import numpy as np

    from . import viz
    from .io import RecordingReader

    rec = RecordingReader(args.rec)
    if not 0 <= args.frame < len(rec):
        raise ValueError(f"{args.rec}: frame {args.frame} out of range (0 .. {len(rec) - 1})")
    depth = rec.depth_mm(args.frame)
    pictures = [viz.caption(viz.depth_image(depth), f"depth, frame {args.frame}")]
    labels = rec.labels(args.frame)
    gt = rec.ground_truth()
    tips = None
    if gt is not None:
        g = next((x for x in gt if x.get("frame") == args.frame), None)
        tips = g.get("fingertips_px") if g else None
    if labels is not None:
        pictures.append(viz.caption(viz.label_image(labels), "part labels"))
    if tips:
        pictures = [viz.draw_fingertips(p, {f: None if uv is None else [uv[0], uv[1] + 18]
                                            for f, uv in tips.items()}) for p in pictures]
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"{out}: is a folder; give the name of a .png file")
    viz.save_png(out, np.hstack(pictures) if len(pictures) > 1 else pictures[0])
    valid = depth[depth > 0]
    span = f"{valid.min():.0f} .. {valid.max():.0f} mm" if valid.size else "no readings"
    print(f"wrote {out} ({rec.meta.width} x {rec.meta.height}, depth {span})")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    import numpy as np

    from . import viz
    from .io import RecordingReader
    from .synth import render_sequence, sequence_poses

    out = Path(args.out)
    rec_dir = out / f"{args.sequence}-{args.noise}"
    own = (rec_dir / "meta.json").is_file() and '"synthetic"' in (rec_dir / "meta.json").read_text()
    poses = sequence_poses(args.sequence)
    render_sequence(poses, rec_dir, noise=args.noise, overwrite=own,
                    extra_meta={"sequence": args.sequence}, progress=_progress("demo"))
    rec = RecordingReader(rec_dir)
    gt = rec.ground_truth()
    idx = np.linspace(0, len(rec) - 1, 6).round().astype(int)
    tiles = []
    for i in idx:
        tips = gt[i]["fingertips_px"]
        tiles.append(viz.caption(viz.draw_fingertips(viz.depth_image(rec.depth_mm(i)), tips),
                                 f"frame {i} depth"))
        tiles.append(viz.caption(viz.label_image(rec.labels(i)), f"frame {i} labels"))
    sheet = out / f"{args.sequence}-{args.noise}.png"
    viz.save_png(sheet, viz.grid(tiles, columns=4))
    print(f"tracker demo: rendered the synthetic '{args.sequence}' sequence ({len(rec)} frames, "
          f"noise {args.noise}) to {rec_dir}\n  contact sheet: {sheet}\n"
          f"  look at one frame: python -m tracker show {rec_dir} --frame 60 --out frame.png")
    return 0


def _shape_options(args: argparse.Namespace) -> dict:
    """Tracker keywords of ``--hand-scale``, ``--shape`` and ``--estimate-build`` (one-line
    errors on bad input)."""
    kw = _size_options(args)
    if getattr(args, "estimate_build", False):
        from .config import TrackerConfig

        kw["config"] = TrackerConfig().estimating_build()
    return kw


def _size_options(args: argparse.Namespace) -> dict:
    import json

    from .model import HandShape

    if getattr(args, "shape", None):
        p = Path(args.shape)
        try:
            obj = json.loads(p.read_text())
        except OSError as e:
            raise ValueError(f"{p}: cannot read ({e.strerror or e})") from None
        except json.JSONDecodeError as e:
            raise ValueError(f"{p}: malformed JSON ({e.msg})") from None
        try:
            shape = HandShape.from_json(obj.get("hand_shape", obj) if isinstance(obj, dict) else obj)
        except ValueError as e:
            raise ValueError(f"{p}: {e}") from None
        return {"shape": shape, "calibrate": False}
    if getattr(args, "hand_scale", None) is not None:
        if not 0.3 < args.hand_scale < 3.0:
            raise ValueError(f"--hand-scale {args.hand_scale:g}: give a factor between 0.3 and 3 "
                             "(1 = the model's adult hand)")
        return {"shape": HandShape(scale=args.hand_scale), "fix_scale": True}
    return {}


def cmd_track(args: argparse.Namespace) -> int:
    from .evaluate import track_recording
    from .io import RecordingReader

    n = len(RecordingReader(args.rec))
    summary = track_recording(args.rec, args.out, hand=args.hand, overwrite=args.overwrite,
                              progress=_progress("track") if n > 30 else None,
                              tracker_kw=_shape_options(args))
    ms = ", ".join(f"{k} {v:.1f}" for k, v in summary.timing_ms.items())
    skipped = f"; {len(summary.skipped)} unreadable frames skipped" if summary.skipped else ""
    print(f"tracked {args.rec}: hand found on {summary.tracked} of {summary.frames} frames{skipped}; "
          f"wrote {args.out}\n  {summary.fps:.1f} frames per second (wall clock, reading included); "
          f"median ms per frame: {ms}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    import json

    from .evaluate import track_recording
    from .io import RecordingReader

    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"{out}: is a folder; give the name of a .json file")
    if out.exists() and not args.overwrite:
        raise ValueError(f"{out}: exists; refusing to overwrite it (pass --overwrite)")
    n = len(RecordingReader(args.rec))
    summary = track_recording(args.rec, None, hand=args.hand, tracker_kw=_shape_options(args),
                              progress=_progress("calibrate") if n > 30 else None)
    shapes = [ln["hand_shape"] for ln in summary.lines if ln.get("hand_found") and "hand_shape" in ln]
    if not shapes:
        raise ValueError(f"{args.rec}: no hand found in any frame, so there is nothing to calibrate")
    shape = shapes[-1]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"hand_shape": shape, "recording": str(args.rec),
                               "frames": summary.frames}, indent=2) + "\n")
    k = ", ".join(f"{f} {v:.3f}" for f, v in shape["finger_scale"].items())
    print(f"calibrated on {args.rec} ({summary.tracked} of {summary.frames} frames with a hand): "
          f"scale {shape['scale']:.3f}; fingers {k}; finger thickness "
          f"{shape.get('finger_thickness', 1.0):.3f}, palm width {shape.get('palm_width', 1.0):.3f}\n"
          f"  wrote {out}; use it with "
          f"python -m tracker track REC --shape {out}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import json

    from .evaluate import (evaluate, fit_of_track, print_fit, print_metrics, read_annotations,
                           read_track, summarize_fit, tips_against_annotations, track_recording)
    from .io import RecordingReader

    rec = RecordingReader(args.rec)
    truth = rec.ground_truth()
    if args.track:
        track = read_track(args.track)
    else:
        track = track_recording(args.rec, None, hand=args.hand, progress=_progress("track"),
                                tracker_kw=_shape_options(args)).lines
    res = {}
    source = f"track {args.track or '(tracked now)'}"
    if truth is not None:
        res, _ = evaluate(track, truth)
        print_metrics(res, f"{args.rec}: {source} against gt.jsonl")
    per = fit_of_track(args.rec, track, hand=args.hand, progress=_progress("fit"))
    res["fit"] = summarize_fit(per)
    print_fit(res["fit"], f"{args.rec}: {source}, label-free fit (no ground truth used)")
    ann = read_annotations(args.rec)
    if ann is not None:
        t = tips_against_annotations(track, ann, rec.intrinsics)
        res["annotated_tips"] = t
        print(f"  annotated tips     {t['detected']} of {t['annotated']} detected, {t['model']} of "
              f"{t['annotated']} on the model, within 15 px with the right name")
    if args.plots:
        _fit_plots(args, per, track)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


def _fit_plots(args: argparse.Namespace, per: list[dict], track: list[dict]) -> None:
    import numpy as np

    from . import viz
    from .bench_real import fit_pictures

    folder = Path(args.plots)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder}: is a file; give a folder for the plots")
    folder.mkdir(parents=True, exist_ok=True)
    d2m = np.array([min(p["data_to_model_mm"], 50.0) for p in per])
    m2d = np.array([100.0 * p["model_to_data"] for p in per])
    curve = np.vstack([viz.line_plot({"data to model": d2m}, "data to model, per frame", "mm",
                                     hline=8.0, hline_label="fits under 8 mm"),
                       viz.line_plot({"model to data": m2d}, "model to data, per frame", "%",
                                     hline=15.0, hline_label="fits under 15 %")])
    viz.save_png(folder / "fit_per_frame.png", curve)
    step = max(1, len(track) // 24)
    sheet = fit_pictures(args.rec, track, folder / "fit_frames.png",
                         frames={t["frame"] for t in track[::step]})
    print(f"  plots: {folder / 'fit_per_frame.png'}, {sheet}")


def cmd_bench(args: argparse.Namespace) -> int:
    from . import bench

    if args.frames is not None and args.frames < 2:
        raise ValueError(f"--frames must be at least 2, got {args.frames}")
    if args.quick and args.name != "variation":
        raise ValueError("--quick is an option of the variation benchmark only")
    kw = {"frames": args.frames} if args.frames else {}
    if args.name == "variation":
        kw.update(quick=args.quick, sequences=args.sequence, plots=args.plots,
                  progress=lambda it, desc: _progress(desc)(it))
    elif args.name == "motions":
        kw.update(progress=lambda it, desc: _progress(desc)(it))
    elif args.name == "tracker":
        kw.update(sequences=args.sequence, plots=args.plots, noises=args.noise,
                  progress=lambda it, desc: _progress(desc)(it))
    elif args.name == "real":
        kw = {"pictures": args.plots or args.pictures, "progress": lambda it, desc: _progress(desc)(it)}
    elif args.name in ("parsing", "fingertips"):
        if args.step:
            kw["step"] = args.step
        kw.update(sequences=args.sequence, pictures=args.pictures,
                  progress=lambda it, desc: _progress(desc)(it))
    bench.run(args.name, json_path=args.json, **kw)
    return 0


def _add_shape_options(s: argparse.ArgumentParser) -> None:
    g = s.add_mutually_exclusive_group()
    g.add_argument("--hand-scale", type=float, default=None, metavar="S",
                   help="the hand's overall size (1 = the model's adult hand, about 190 mm from "
                   "wrist to middle fingertip); default: estimated while tracking")
    g.add_argument("--shape", metavar="SHAPE.json", help="a hand shape written by calibrate "
                   "(scale and finger lengths), kept as it is")
    _add_build_option(s)


def _add_build_option(s: argparse.ArgumentParser) -> None:
    s.add_argument("--estimate-build", action="store_true",
                   help="also estimate the fingers' thickness and the palm's width (off by default: "
                   "on rendered hands it fixes hands of another build, on real SR305 frames it "
                   "is not yet reliable)")


def build_parser() -> argparse.ArgumentParser:
    from .noise import NOISES
    from .synth import SEQUENCES

    p = _Parser(prog="python -m tracker", description=(
        "Markerless hand tracker for depth cameras (Liang et al. 2013). Recordings are folders "
        "in the format of docs/conventions.md (meta.json, depth/NNNNNN.png, ...)."))
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    s = sub.add_parser("synth", help="render a synthetic sequence with ground truth",
                       description="Render one of the six synthetic sequences of the paper's "
                       "section 9, or your own poses, to a recording with labels and gt.jsonl.")
    what = s.add_mutually_exclusive_group(required=True)
    what.add_argument("--sequence", choices=SEQUENCES, help="one of the six sequences")
    what.add_argument("--poses", metavar="POSES.jsonl", help="one JSON object per frame with "
                      "palm_center (m), global_rotation_deg, angles_deg (missing angles are 0)")
    s.add_argument("--noise", choices=NOISES, default="none",
                   help="sensor noise model, with its camera: kinect (Kinect v1 class, 320 x 240, "
                   "fx 285), tof (Kinect v2 / Azure Kinect class, 512 x 424, fx 365), sr305 "
                   "(Intel RealSense SR305, 640 x 480, fx 476, 0.125 mm units); none: no noise, "
                   "the Kinect camera (default)")
    s.add_argument("--hand", choices=("right", "left"), default="right", help="default: right")
    s.add_argument("--scale", type=float, default=1.0, help="hand size factor (default: 1.0)")
    s.add_argument("--seed", type=int, default=0, help="seed of the motion drift and noise")
    s.add_argument("--out", required=True, metavar="DIR", help="recording folder to write")
    s.add_argument("--overwrite", action="store_true", help="replace a recording already at DIR")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("show", help="write a picture of one frame of a recording",
                       description="Depth colour-mapped (near warm, far cold), part labels and "
                       "ground-truth fingertips when the recording has them.")
    s.add_argument("rec", metavar="REC", help="recording folder")
    s.add_argument("--frame", type=int, default=0, help="frame number (default: 0)")
    s.add_argument("--out", required=True, metavar="PNG", help="picture to write")
    s.set_defaults(func=cmd_show)

    s = sub.add_parser("demo", help="render a synthetic sequence and a contact sheet of it",
                       description="The demo run by ./run.sh until the instrument app lands.")
    s.add_argument("--sequence", choices=SEQUENCES, default="grasp-rotation")
    s.add_argument("--noise", choices=NOISES, default="kinect")
    s.add_argument("--out", default="out/demo", metavar="DIR", help="default: out/demo")
    s.set_defaults(func=cmd_demo)

    s = sub.add_parser("track", help="track a recording and write the track output",
                       description="Track every frame of a recording (any resolution) and write "
                       "one JSON line per frame (the track output of docs/conventions.md). Unreadable frames are "
                       "reported and skipped.")
    s.add_argument("rec", metavar="REC", help="recording folder")
    s.add_argument("--out", required=True, metavar="FILE.jsonl", help="track output to write")
    s.add_argument("--hand", choices=("right", "left"), default=None,
                   help="default: the recording's hand (right when unknown)")
    _add_shape_options(s)
    s.add_argument("--overwrite", action="store_true", help="replace FILE.jsonl if it exists")
    s.set_defaults(func=cmd_track)

    s = sub.add_parser("calibrate", help="estimate a hand's size and finger lengths from a recording",
                       description="Track a recording while estimating the hand's shape (the "
                       "overall scale and each finger's length factor, from frames that show the "
                       "open hand) and write it as JSON, for track --shape.")
    s.add_argument("rec", metavar="REC", help="recording folder")
    s.add_argument("--out", required=True, metavar="SHAPE.json", help="hand shape to write")
    s.add_argument("--hand", choices=("right", "left"), default=None,
                   help="default: the recording's hand (right when unknown)")
    s.add_argument("--hand-scale", type=float, default=None, metavar="S",
                   help="keep this overall scale and estimate only the finger lengths")
    _add_build_option(s)
    s.add_argument("--overwrite", action="store_true", help="replace SHAPE.json if it exists")
    s.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("eval", help="score a track of a recording, with or without ground truth",
                       description="The label-free fit of a track (does the fitted model explain "
                       "the depth? docs/conventions.md), on any recording; with gt.jsonl also the "
                       "local pose error, global rotation error and fingertip metrics; with "
                       "annotations.json the marked fingertips found within 15 px.")
    s.add_argument("rec", metavar="REC", help="recording folder")
    s.add_argument("--track", metavar="FILE.jsonl", help="track output (default: track REC now)")
    s.add_argument("--hand", choices=("right", "left"), default=None, help="when tracking now")
    _add_shape_options(s)
    s.add_argument("--plots", metavar="DIR", help="write the per-frame fit curve and pictures of "
                   "the model over the depth here")
    s.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("bench", help="run a benchmark and print its table",
                       description="Speed and accuracy benchmarks; figures go in the README. "
                       "Without a name: the whole tracker on the six sequences, clean and noisy, "
                       "beside the paper's figures.")
    s.add_argument("name", nargs="?", default="tracker",
                   choices=("tracker", "real", "render", "parsing", "fingertips", "variation", "motions"),
                   help="tracker (default): "
                   "the whole tracker, pose errors and speed per stage, then the real recordings; "
                   "real: the real recordings of assets/real, label-free, and each annotated frame held "
                   "still 30 frames (2 to 3 min); render: renderer "
                   "speed at 320 x 240; parsing: detection + hand parsing on the six sequences "
                   "(Table 1); fingertips: fingertip localization with its ablations; variation: "
                   "the six motions crossed with hand scales, finger lengths, the left hand, wrist "
                   "bends, palm tilts and the camera noise models (about 15 min; --quick: 2 to 3); "
                   "motions: held gestures (pointing, V, pinch, fist, thumb up) with hand sizes, "
                   "cameras, distances of 0.35 to 1 m and palm turns to 150 deg (about 8 min)")
    s.add_argument("--noise", action="append", choices=("kinect", "none"),
                   help="tracker: only this noise (repeatable; default: both)")
    s.add_argument("--plots", metavar="DIR", help="tracker, variation: write error curves and "
                   "frame strips (tracker) or per-cell bars and curves (variation) here")
    s.add_argument("--frames", type=int, default=None,
                   help="frames per sequence (default: all; render: 300; variation: 150 per cell; "
                   "motions: 210 per cell)")
    s.add_argument("--quick", action="store_true",
                   help="variation: one cell of each kind, 45 frames each")
    s.add_argument("--step", type=int, default=None,
                   help="evaluate every n-th frame (default: parsing 1, fingertips 3)")
    s.add_argument("--sequence", action="append", choices=SEQUENCES,
                   help="tracker, parsing, fingertips, variation: only this sequence (repeatable; "
                   "default: all six)")
    s.add_argument("--pictures", metavar="DIR", help="parsing, fingertips: save example pictures here")
    s.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    s.set_defaults(func=cmd_bench)
    return p


def report_missing_package(prog: str, e: ModuleNotFoundError) -> None:
    """One line on stderr for a Python package that is not installed (run outside the
    set-up's .venv)."""
    print(f"{prog}: error: the Python package {e.name!r} is not installed; ./run.sh or ./test.sh "
          "sets everything up in .venv (then use .venv/bin/python)", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    try:
        from .io import RecordingError
        from .render import RenderError
    except ModuleNotFoundError as e:
        report_missing_package("python -m tracker", e)
        return 1

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (RecordingError, RenderError, *CLI_ERRORS) as e:
        print(f"python -m tracker {args.command}: error: {e}", file=sys.stderr)
        return 1
    except ModuleNotFoundError as e:
        report_missing_package(f"python -m tracker {args.command}", e)
        return 1
    except KeyboardInterrupt:
        print(f"python -m tracker {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
