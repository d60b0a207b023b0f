"""``python -m app soak``: its verdict from the app's stats lines, and a short run end to end."""

import os
import subprocess
import sys

import pytest

from app.soak import Sample, SoakResult, _judge, _samples, parse_args, renice_descendants, report

from .conftest import ROOT
from .test_app_browser import chromium_or_skip


def stats_log(rss, fps=30.0, every=10.0, errors=0):
    frames, lines = 0, []
    for k, mb in enumerate(rss):
        frames += int(fps[k] * every) if isinstance(fps, list) else int(fps * every)
        lines.append(f"app: stats: up {k * every + 0.1:.1f} s, 29.9 fps, {frames} frames, {k * 3} notes, "
                     f"{errors} errors, 10 tabs, rss {mb:.1f} MB")
    return "\n".join(["app: open http://127.0.0.1:1 in a browser (Ctrl-C to stop)", *lines])


def judged(log, *argv):
    args = parse_args(["--minutes", "2", "--warmup", "20", *argv])
    r = SoakResult(2, "synthetic", 10, samples=_samples(log), exit_status=0)
    _judge(r, args)
    return r, args


def test_the_soak_reads_the_apps_stats_lines():
    s = _samples(stats_log([250.0, 260.5]))
    assert s == [Sample(0.1, 29.9, 300, 0, 0, 10, 250.0), Sample(10.1, 29.9, 600, 3, 0, 10, 260.5)]


def test_a_steady_app_passes():
    r, args = judged(stats_log([160, 250, 270, 271, 270, 272, 271, 273, 272, 271, 272, 273]))
    assert r.passed, r.reasons
    text = "\n".join(report(r, args.warmup))
    assert "memory (RSS): 270.0 MB at 20 s, 273.0 MB at the end: +3.0 MB" in text
    assert "median 30.0" in text and text.endswith("soak: PASS")


def test_memory_growth_errors_and_a_falling_frame_rate_fail():
    r, _ = judged(stats_log([250, 260, 270, 280, 290, 300, 305, 310]))
    assert not r.passed and r.reasons == ["memory grew by 40.0 MB (more than 30)"]
    r, _ = judged(stats_log([250] * 12, fps=[30] * 6 + [20] * 6))
    assert not r.passed and r.reasons == ["the frame rate fell from 30.0 to 20.0 fps"]
    r, _ = judged(stats_log([250, 250, 250, 250]))                    # 2 lines after the warm-up
    assert r.reasons == ["fewer than 3 stats lines of the app after the warm-up of 20 s"]
    r, _ = judged(stats_log([250] * 8, errors=2) + "\napp: warning: tracking frame 3 failed: boom")
    r.app_problems = ["app: warning: tracking frame 3 failed: boom"]
    _judge(r, parse_args(["--minutes", "2", "--warmup", "20"]))
    assert r.reasons == ["the app counted 2 errors", "1 warning or error lines in the app's log"]


def test_bad_soak_arguments_are_one_line(capsys):
    with pytest.raises(SystemExit):
        parse_args(["--minutes", "1", "--warmup", "60"])
    assert "--warmup (60 s) must be shorter than the soak (1 min)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parse_args(["--json", "/nonexistent/dir/soak.json"])
    assert "--json /nonexistent/dir/soak.json: folder /nonexistent/dir does not exist" in capsys.readouterr().err
    assert renice_descendants(0) == 0


@pytest.mark.slow
def test_a_short_soak_runs_end_to_end(tmp_path):
    chromium_or_skip()
    # too short for a steady frame rate (its judge is tested above): --fps-tolerance 1
    res = subprocess.run([sys.executable, "-m", "app", "soak", "--minutes", "0.6", "--tabs", "2",
                          "--warmup", "10", "--tab-life", "15", "20", "--fps-tolerance", "1",
                          "--json", str(tmp_path / "soak.json")],
                         cwd=ROOT, capture_output=True, text=True, timeout=240,
                         env={**os.environ, "PYOPENGL_PLATFORM": "egl"})
    assert res.returncode == 0, res.stdout + res.stderr
    lines = res.stdout.splitlines()
    assert lines[-1] == "soak: PASS" and any(line.startswith("soak: memory (RSS): ") for line in lines)
    assert any("tabs connected to the app" in line and "max 2" in line for line in lines), res.stdout
    assert (tmp_path / "soak.json").stat().st_size > 200
