"""Tests of tracker.io: the recording folder format, reader checks and writer safety."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tracker.camera import Intrinsics
from tracker.io import Frame, RecordingError, RecordingMeta, RecordingReader, RecordingWriter, read_meta

SR305 = Path(__file__).resolve().parents[1] / "assets" / "real" / "sr305-open-hand"
W, H = 32, 24


def make_meta(unit: float = 1.0, **extra) -> RecordingMeta:
    K = Intrinsics(fx=30.0, fy=30.0, cx=15.5, cy=11.5, width=W, height=H)
    return RecordingMeta(W, H, K, depth_unit_mm=unit, fps=30.0, hand="right", source="synthetic",
                         extra=extra)


def write_rec(path: Path, n: int = 3, unit: float = 1.0) -> Path:
    rng = np.random.default_rng(0)
    with RecordingWriter(path, make_meta(unit)) as w:
        for _ in range(n):
            w.write(rng.uniform(300, 900, (H, W)))
    return path


def raises_one_line(path_part: str, problem: str, fn, *args):
    """``fn(*args)`` raises a one-line RecordingError naming ``path_part`` and ``problem``."""
    with pytest.raises(RecordingError, match=re.escape(path_part) + ".*: .*" + problem) as info:
        fn(*args)
    assert "\n" not in str(info.value)
    return info.value


@pytest.mark.parametrize("unit", [1.0, 0.125])
def test_round_trip(tmp_path, unit):
    rng = np.random.default_rng(1)
    depth = [rng.uniform(200, 2000, (H, W)).astype(np.float32) for _ in range(3)]
    depth[0][0, :4] = [0, np.nan, -5, 1e9]  # no reading, NaN, negative, too far
    labels = [rng.integers(0, 8, (H, W), dtype=np.uint8) for _ in range(3)]
    gts = [{"joints": [[0.1 * i, 0.2, -0.5]], "note": f"f{i}"} for i in range(3)]
    times = [0.0, 0.0333, 0.0671]
    with RecordingWriter(tmp_path / "rec", make_meta(unit, operator="anna")) as w:
        for i in range(3):
            assert w.write(depth[i], labels=labels[i], gt=gts[i], t=times[i]) == i

    r = RecordingReader(tmp_path / "rec")
    assert len(r) == 3 and r.has_labels and r.meta == make_meta(unit, operator="anna")
    assert r.intrinsics == make_meta().intrinsics
    assert np.array_equal(r.timestamps, times) and r.timestamps.dtype == np.float64
    assert r.ground_truth() == [{**g, "frame": i} for i, g in enumerate(gts)]
    for i, f in enumerate(r):
        assert isinstance(f, Frame) and f.index == i and f.t == times[i]
        assert f.depth_mm.dtype == np.float32 and f.depth_mm.shape == (H, W)
        expect = np.clip(np.nan_to_num(depth[i], nan=0.0), 0, 65535 * unit)
        assert np.abs(f.depth_mm - expect).max() <= unit
        assert f.labels.dtype == np.uint8 and np.array_equal(f.labels, labels[i])
    assert r.depth_raw(0)[0, :4].tolist() == [0, 0, 0, 65535]
    assert np.array_equal(r.depth_mm(1), r.depth_raw(1) * np.float32(unit))
    assert r.frame(-1).index == 2
    with pytest.raises(IndexError, match="frame index 3 out of range .* 3 frames"):
        r.depth_mm(3)


def test_raw_write_and_defaults(tmp_path):
    raw = np.arange(W * H, dtype=np.uint16).reshape(H, W)
    with RecordingWriter(tmp_path / "rec", make_meta(0.5)) as w:
        w.write(raw, raw=True)
        with pytest.raises(ValueError, match=r"shape \(24, 31\), expected .*\(24, 32\)"):
            w.write(np.zeros((H, W - 1)))
        with pytest.raises(ValueError, match="labels must be given for every frame or for none"):
            w.write(raw, labels=np.zeros((H, W), np.uint8), raw=True)
    r = RecordingReader(tmp_path / "rec")
    assert np.array_equal(r.depth_raw(0), raw) and r.labels(0) is None and not r.has_labels
    assert r.ground_truth() is None and np.array_equal(r.timestamps, [0.0])


def test_opens_sr305_example():
    r = RecordingReader(SR305)
    assert len(r) == 8 and (r.meta.width, r.meta.height) == (640, 480)
    assert r.meta.depth_unit_mm == 0.125 and r.meta.hand == "right"
    assert not r.has_labels and r.labels(0) is None and r.ground_truth() is None
    assert np.allclose(r.timestamps, np.arange(8) / 1.5)
    for f in r:
        assert f.depth_mm.shape == (480, 640) and f.depth_mm.dtype == np.float32
        assert 200 < np.median(f.depth_mm[f.depth_mm > 0]) < 2000


# --- bad inputs: each error names the file and the problem, on one line ---------------------

def test_missing_meta(tmp_path):
    rec = write_rec(tmp_path / "rec")
    (rec / "meta.json").unlink()
    raises_one_line("rec/meta.json", "missing meta.json", RecordingReader, rec)


def test_malformed_json(tmp_path):
    rec = write_rec(tmp_path / "rec")
    (rec / "meta.json").write_text('{"format": "hand-depth-recording",\n "width": 32,,}')
    raises_one_line("rec/meta.json", "malformed JSON at line 2", RecordingReader, rec)


def edit_meta(rec: Path, **changes) -> None:
    d = json.loads((rec / "meta.json").read_text())
    d.update(changes)
    d = {k: v for k, v in d.items() if v is not None}
    (rec / "meta.json").write_text(json.dumps(d))


def test_missing_field(tmp_path):
    rec = write_rec(tmp_path / "rec")
    edit_meta(rec, height=None)
    raises_one_line("rec/meta.json", 'missing field "height"', read_meta, rec)
    edit_meta(rec, height=H, intrinsics={"fx": 1, "fy": 1, "cx": 0})
    raises_one_line("rec/meta.json", 'missing field "intrinsics.cy"', RecordingReader, rec)


def test_zero_depth_unit(tmp_path):
    rec = write_rec(tmp_path / "rec")
    edit_meta(rec, depth_unit_mm=0)
    raises_one_line("rec/meta.json", 'field "depth_unit_mm" must be a positive number, got 0$',
                    RecordingReader, rec)


def test_wrong_format_and_hand(tmp_path):
    rec = write_rec(tmp_path / "rec")
    edit_meta(rec, format="rgb-video")
    raises_one_line("rec/meta.json", 'field "format" must be "hand-depth-recording", got "rgb-video"',
                    RecordingReader, rec)
    edit_meta(rec, format="hand-depth-recording", hand="both")
    raises_one_line("rec/meta.json", 'field "hand" must be one of right, left, unknown', read_meta, rec)


def test_8bit_png(tmp_path):
    rec = write_rec(tmp_path / "rec")
    cv2.imwrite(str(rec / "depth" / "000001.png"), np.full((H, W), 7, np.uint8))
    r = RecordingReader(rec)
    raises_one_line("rec/depth/000001.png", "8-bit PNG, expected 16-bit", r.depth_mm, 1)


def test_colour_png(tmp_path):
    rec = write_rec(tmp_path / "rec")
    cv2.imwrite(str(rec / "depth" / "000002.png"), np.zeros((H, W, 3), np.uint16))
    r = RecordingReader(rec)
    raises_one_line("rec/depth/000002.png", r"colour PNG \(3 channels\)", r.depth_raw, 2)


def test_size_mismatch(tmp_path):
    rec = write_rec(tmp_path / "rec")
    cv2.imwrite(str(rec / "depth" / "000000.png"), np.zeros((10, 20), np.uint16))
    r = RecordingReader(rec)
    raises_one_line("rec/depth/000000.png", "image is 20x10, meta.json says 32x24", r.frame, 0)


def test_truncated_png(tmp_path, capfd):
    rec = write_rec(tmp_path / "rec")
    p = rec / "depth" / "000001.png"
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    r = RecordingReader(rec)
    raises_one_line("rec/depth/000001.png", r"truncated PNG \(no IEND chunk\)", r.depth_mm, 1)
    assert "libpng" not in capfd.readouterr().err


def test_not_a_png(tmp_path):
    rec = write_rec(tmp_path / "rec")
    (rec / "depth" / "000000.png").write_bytes(b"hello")
    raises_one_line("rec/depth/000000.png", "not a PNG file", RecordingReader(rec).depth_mm, 0)


def test_gap_in_frame_numbers(tmp_path):
    rec = write_rec(tmp_path / "rec", n=4)
    (rec / "depth" / "000002.png").unlink()
    raises_one_line("rec/depth/000002.png", "missing depth frame file", RecordingReader, rec)


def test_missing_label_file(tmp_path):
    rec = write_rec(tmp_path / "rec")
    (rec / "labels").mkdir()
    cv2.imwrite(str(rec / "labels" / "000000.png"), np.zeros((H, W), np.uint8))
    raises_one_line("rec/labels/000001.png", "missing labels frame file", RecordingReader, rec)


def test_not_a_folder(tmp_path):
    raises_one_line("nowhere", "recording folder does not exist", RecordingReader, tmp_path / "nowhere")
    (tmp_path / "file.txt").write_text("x")
    raises_one_line("file.txt", "not a folder", RecordingReader, tmp_path / "file.txt")


def test_malformed_gt_line(tmp_path):
    rec = write_rec(tmp_path / "rec")
    (rec / "gt.jsonl").write_text('{"frame": 0}\n{"frame": 1, "joints": [1, 2\n')
    raises_one_line("rec/gt.jsonl", "line 2: malformed JSON", RecordingReader(rec).ground_truth)


def test_malformed_timestamps_line(tmp_path):
    rec = write_rec(tmp_path / "rec")
    (rec / "timestamps.csv").write_text("frame,t\n0,0.0\n1,abc\n2,0.1\n")
    r = RecordingReader(rec)
    raises_one_line("rec/timestamps.csv", "line 3: expected", lambda: r.timestamps)


def test_empty_depth_folder(tmp_path):
    rec = write_rec(tmp_path / "rec")
    shutil.rmtree(rec / "depth")
    (rec / "depth").mkdir()
    raises_one_line("rec/depth", "no frames", RecordingReader, rec)
    (rec / "depth").rmdir()
    raises_one_line("rec/depth", "missing depth folder", RecordingReader, rec)


# --- writer safety -------------------------------------------------------------------------

def test_writer_refuses_non_empty_folder(tmp_path):
    rec = write_rec(tmp_path / "rec")
    (rec / "notes.txt").write_text("my notes")
    before = {p: p.read_bytes() for p in rec.rglob("*") if p.is_file()}
    raises_one_line("rec", "folder is not empty", RecordingWriter, rec, make_meta())
    assert {p: p.read_bytes() for p in rec.rglob("*") if p.is_file()} == before

    with RecordingWriter(rec, make_meta(0.25), overwrite=True) as w:
        w.write(np.full((H, W), 500.0))
    assert (rec / "notes.txt").read_text() == "my notes"  # not a recording file: kept
    r = RecordingReader(rec)
    assert len(r) == 1 and r.meta.depth_unit_mm == 0.25 and np.all(r.depth_mm(0) == 500)
