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


def cmd_track(args: argparse.Namespace) -> int:
    from .evaluate import track_recording
    from .io import RecordingReader

    n = len(RecordingReader(args.rec))
    summary = track_recording(args.rec, args.out, hand=args.hand, overwrite=args.overwrite,
                              progress=_progress("track") if n > 30 else None)
    ms = ", ".join(f"{k} {v:.1f}" for k, v in summary.timing_ms.items())
    skipped = f"; {len(summary.skipped)} unreadable frames skipped" if summary.skipped else ""
    print(f"tracked {args.rec}: hand found on {summary.tracked} of {summary.frames} frames{skipped}; "
          f"wrote {args.out}\n  median ms per frame: {ms}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import json

    from .evaluate import evaluate, print_metrics, read_track, track_recording
    from .io import RecordingReader

    rec = RecordingReader(args.rec)
    truth = rec.ground_truth()
    if truth is None:
        raise ValueError(f"{args.rec}: has no gt.jsonl, so there is nothing to compare with")
    if args.track:
        track = read_track(args.track)
    else:
        track = track_recording(args.rec, None, hand=args.hand, progress=_progress("track")).lines
    res, _ = evaluate(track, truth)
    print_metrics(res, f"{args.rec}: track {args.track or '(tracked now)'} against gt.jsonl")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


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
    elif args.name == "tracker":
        kw.update(sequences=args.sequence, plots=args.plots, noises=args.noise,
                  progress=lambda it, desc: _progress(desc)(it))
    elif args.name in ("parsing", "fingertips"):
        if args.step:
            kw["step"] = args.step
        kw.update(sequences=args.sequence, pictures=args.pictures,
                  progress=lambda it, desc: _progress(desc)(it))
    bench.run(args.name, json_path=args.json, **kw)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .noise import NOISES
    from .synth import SEQUENCES

    p = _Parser(prog="python -m tracker", description=(
        "Markerless hand tracker for depth cameras (Liang et al. 2013). Recordings are folders "
        "in the format of DESIGN.md (meta.json, depth/NNNNNN.png, ...)."))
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
                       "one JSON line per frame (DESIGN.md's track output). Unreadable frames are "
                       "reported and skipped.")
    s.add_argument("rec", metavar="REC", help="recording folder")
    s.add_argument("--out", required=True, metavar="FILE.jsonl", help="track output to write")
    s.add_argument("--hand", choices=("right", "left"), default=None,
                   help="default: the recording's hand (right when unknown)")
    s.add_argument("--overwrite", action="store_true", help="replace FILE.jsonl if it exists")
    s.set_defaults(func=cmd_track)

    s = sub.add_parser("eval", help="compare a track of a recording with its ground truth",
                       description="Local pose error, global rotation error, fingertip metrics "
                       "(DESIGN.md) of a track against the recording's gt.jsonl.")
    s.add_argument("rec", metavar="REC", help="recording folder with gt.jsonl")
    s.add_argument("--track", metavar="FILE.jsonl", help="track output (default: track REC now)")
    s.add_argument("--hand", choices=("right", "left"), default=None, help="when tracking now")
    s.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("bench", help="run a benchmark and print its table",
                       description="Speed and accuracy benchmarks; figures go in the README. "
                       "Without a name: the whole tracker on the six sequences, clean and noisy, "
                       "beside the paper's figures.")
    s.add_argument("name", nargs="?", default="tracker",
                   choices=("tracker", "render", "parsing", "fingertips", "variation"),
                   help="tracker (default): "
                   "the whole tracker, pose errors and speed per stage; render: renderer "
                   "speed at 320 x 240; parsing: detection + hand parsing on the six sequences "
                   "(Table 1); fingertips: fingertip localization with its ablations; variation: "
                   "the six motions crossed with hand scales, finger lengths, the left hand, wrist "
                   "bends, palm tilts and the camera noise models (about 15 min; --quick: 2 to 3)")
    s.add_argument("--noise", action="append", choices=("kinect", "none"),
                   help="tracker: only this noise (repeatable; default: both)")
    s.add_argument("--plots", metavar="DIR", help="tracker, variation: write error curves and "
                   "frame strips (tracker) or per-cell bars and curves (variation) here")
    s.add_argument("--frames", type=int, default=None,
                   help="frames per sequence (default: all; render: 300; variation: 150 per cell)")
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


def main(argv: list[str] | None = None) -> int:
    from .io import RecordingError
    from .render import RenderError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (RecordingError, RenderError, *CLI_ERRORS) as e:
        print(f"python -m tracker {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"python -m tracker {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
