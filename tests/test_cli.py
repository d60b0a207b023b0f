"""Every CLI error is one clear line on stderr and a non-zero exit."""
import json
import subprocess
import sys

import cv2
import pytest

from .conftest import ROOT, REAL_DATA, one_line_error


def run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "tracker", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_help():
    res = run("--help")
    assert res.returncode == 0 and "synth" in res.stdout and "show" in res.stdout
    assert "--poses" in run("synth", "--help").stdout


def test_show_real_frame(tmp_path):
    out = tmp_path / "f.png"
    res = run("show", REAL_DATA / "sr305-open-hand", "--frame", 3, "--out", out)
    assert res.returncode == 0, res.stderr
    img = cv2.imread(str(out))
    assert img.shape[1] == 640 and img.shape[0] > 480


def test_show_errors(tmp_path):
    one_line_error(run("show", tmp_path / "nope", "--out", tmp_path / "x.png"), "nope", "does not exist")
    one_line_error(run("show", REAL_DATA / "sr305-open-hand", "--frame", 99, "--out",
                       tmp_path / "x.png"), "frame 99 out of range")
    one_line_error(run("show", REAL_DATA / "sr305-open-hand", "--out", tmp_path), "is a folder")
    one_line_error(run("show", REAL_DATA / "sr305-open-hand", "--out",
                       tmp_path / "no" / "dir" / "x.png"), "could not write")


def test_synth_errors(tmp_path):
    one_line_error(run("synth", "--sequence", "juggle", "--out", tmp_path / "a"), "invalid choice")
    one_line_error(run("synth", "--out", tmp_path / "a"), "--sequence", "--poses")
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes.txt").write_text("mine")
    one_line_error(run("synth", "--sequence", "grasp", "--out", tmp_path / "user"), "not empty")
    assert (tmp_path / "user" / "notes.txt").read_text() == "mine"      # untouched
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"angles_deg": {"index_pip_flex": 20}}) + "\n{oops\n")
    one_line_error(run("synth", "--poses", bad, "--out", tmp_path / "b"), "bad.jsonl line 2")
    bad.write_text(json.dumps({"angles_deg": {"index_pip_flex": 150}}) + "\n")
    one_line_error(run("synth", "--poses", bad, "--out", tmp_path / "b"), "line 1",
                   "index_pip_flex = 150.0 outside [0, 110]")
    one_line_error(run("synth", "--poses", tmp_path / "missing.jsonl", "--out", tmp_path / "b"),
                   "missing.jsonl")
    one_line_error(run("synth", "--sequence", "grasp", "--scale", "-1", "--out", tmp_path / "c"),
                   "scale must be positive")


@pytest.mark.slow
def test_demo(tmp_path):
    res = run("demo", "--sequence", "abduction", "--out", tmp_path, timeout=300)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "abduction-kinect.png").is_file()
    assert run("demo", "--sequence", "abduction", "--out", tmp_path, timeout=300).returncode == 0


@pytest.mark.parametrize("module,args,status", [
    ("tracker", ["track", "some/rec", "--out", "t.jsonl"], 1),
    ("app", ["--source", "synthetic"], 2),
])
def test_a_missing_package_is_one_line_naming_it_and_the_set_up(module, args, status):
    # run outside the set-up's .venv, an import fails: one line names the package and the
    # set-up, not a traceback from deep inside (cv2 is blocked as a missing package is)
    code = (f"import sys; sys.modules['cv2'] = None; from {module}.__main__ import main; "
            f"sys.exit(main({args!r}))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    one_line_error(res, "'cv2' is not installed", "./run.sh")
    assert res.returncode == status


def test_estimate_build_turns_on_the_builds_estimate():
    """--estimate-build (track, calibrate, eval) gives the tracker a config estimating the
    fingers' thickness and the palm's width; without it the default config (off)."""
    from tracker.__main__ import _shape_options, build_parser

    parse = build_parser().parse_args
    kw = _shape_options(parse(["track", "REC", "--out", "t.jsonl", "--estimate-build"]))
    assert kw["config"].shape.estimate_thickness and kw["config"].shape.estimate_palm_width
    kw = _shape_options(parse(["calibrate", "REC", "--out", "s.json", "--hand-scale", "0.9",
                               "--estimate-build"]))
    assert kw["shape"].scale == 0.9 and kw["fix_scale"] and kw["config"].shape.estimate_thickness
    assert "config" not in _shape_options(parse(["track", "REC", "--out", "t.jsonl"]))
    assert "config" not in _shape_options(parse(["eval", "REC"]))
