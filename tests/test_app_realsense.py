"""The RealSense source on a fake pyrealsense2 (frames, intrinsics, depth scale, drops,
failures, recording), and ``--source realsense`` with no camera: one line, then the demo."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from app.config import AppConfig, SourceConfig
from app.instrument import Instrument
from app.process import AppProcess
from app.realsense import RealSenseSource, search_realsense
from app.serve import free_port
from app.sources import SourceError, fit_depth
from tracker.camera import Intrinsics
from tracker.io import RecordingReader

from .fakes import FakeRealSense, FakeTracker, wait_for


def test_an_sr305_gives_its_own_intrinsics_and_depth_scale():
    rs = FakeRealSense()                                      # 640 x 480, 1/8 mm, fx 476
    cam = RealSenseSource.open(SourceConfig(), rs=rs)
    assert rs.started == ("0123", (640, 480)) and rs.requests[0][2:] == ("z16", 30)
    raw_K = Intrinsics(476.0, 476.0, 319.5 + 3.5, 239.5 - 2.0, 640, 480)
    assert cam.K_raw == raw_K and cam.unit_mm == pytest.approx(0.125)
    assert cam.name == "Intel RealSense SR305 0123" and cam.realtime and cam.kind == "realsense"
    _, K320 = fit_depth(np.zeros((480, 640), np.float32), raw_K, 320, 240)
    assert cam.intrinsics == K320 == raw_K.scaled(320, 240)
    rs.queue([7, 8])
    first = cam.read()                                        # both queued frames at once
    assert [r.data[0, 0] for r in first.delivered] == [4007, 4008]
    assert all(r.data.shape == (480, 640) and r.data.dtype == np.uint16 and r.unit_mm == pytest.approx(0.125)
               and r.intrinsics == raw_K for r in first.delivered)
    assert first.depth_mm.shape == (240, 320) and np.all(first.depth_mm == pytest.approx(4008 * 0.125))
    assert first.t == pytest.approx(1 / 30, abs=1e-6)
    first.delivered[0].data[:] = 0                            # our copy, not the camera's buffer
    assert rs.framesets == []
    rs.queue([11])                                            # the camera lost 9 and 10
    later = cam.read()
    assert later.delivered[0].dropped_before == 2 and cam.dropped == 2 and later.index == 1
    assert later.t == pytest.approx(4 / 30, abs=1e-6)
    with pytest.raises(SourceError, match=r"the RealSense camera sent no frame for 2 s \(unplugged\?\)"):
        cam.read()
    rs.fail = RuntimeError("failed to set power state")
    with pytest.raises(SourceError, match=r"the RealSense camera stopped \(failed to set power state\)"):
        cam.read()
    cam.close()
    assert rs.stopped


def test_a_d400_at_1_mm_and_a_size_it_does_not_offer():
    rs = FakeRealSense("Intel RealSense D435", "9876", "D400", offered=[(848, 480)], unit_m=0.001, fx=420.0)
    cam = RealSenseSource.open(SourceConfig(), rs=rs)
    assert rs.started == ("9876", (848, 480)) and cam.unit_mm == pytest.approx(1.0)
    assert (cam.K_raw.width, cam.K_raw.fx) == (848, 420.0)
    rs.queue([0])
    frame = cam.read()
    assert frame.depth_mm.shape == (240, 320) and np.all(frame.depth_mm == 4000.0)
    assert frame.delivered[0].data.shape == (480, 848)


def test_no_realsense_attached_is_found_in_bounded_time():
    t0 = time.monotonic()
    assert search_realsense(3.0, FakeRealSense(attached=False)) == ([], "no device attached")
    with pytest.raises(SourceError, match=r"^no RealSense camera found \(no device attached\)$"):
        RealSenseSource.open(SourceConfig(), rs=FakeRealSense(attached=False))
    hangs = FakeRealSense()
    hangs.context = lambda: time.sleep(30)
    with pytest.raises(SourceError, match=r"no RealSense camera found \(the RealSense search did not finish within 0.5 s\)"):
        RealSenseSource.open(SourceConfig(realsense_search_s=0.5), rs=hangs)
    assert time.monotonic() - t0 < 3
    devices, why = search_realsense(3.0)                      # the real pyrealsense2, whatever is attached
    assert isinstance(devices, list) and (devices or why)
    assert time.monotonic() - t0 < 7


def test_a_bad_depth_scale_or_frame_is_a_one_line_error():
    rs = FakeRealSense(unit_m=0.0)
    with pytest.raises(SourceError, match="depth scale of 0.0 mm"):
        RealSenseSource.open(SourceConfig(), rs=rs)
    rs = FakeRealSense()
    cam = RealSenseSource.open(SourceConfig(), rs=rs)
    rs.queue([1])
    rs.framesets[0].depth.data = np.zeros((240, 320), np.uint16)
    with pytest.raises(SourceError, match=r"depth frame of shape \(240, 320\), expected \(480, 640\)"):
        cam.read()


def test_realsense_frames_are_all_recorded_at_its_unit(tmp_path):
    rs = FakeRealSense()
    cam = RealSenseSource.open(SourceConfig(), rs=rs)
    numbers = [0, 1, 2, 5, 6]                                  # the camera lost 3 and 4
    rs.queue(numbers)
    inst = Instrument(AppConfig(), lambda spec: None, tracker_factory=FakeTracker, record=tmp_path / "take")
    inst.start(cam)
    assert wait_for(lambda: inst.snapshot().frames >= 1 and not rs.framesets)
    assert wait_for(lambda: inst.errors >= 1)                  # then no more frames: shown, not lost
    inst.stop()
    rec = RecordingReader(tmp_path / "take")
    assert (rec.meta.width, rec.meta.height, rec.meta.depth_unit_mm) == (640, 480, 0.125)
    assert rec.intrinsics == cam.K_raw and rec.meta.source == "realsense"
    assert [int(rec.depth_raw(i)[0, 0]) - 4000 for i in range(len(rec))] == numbers
    assert np.allclose(rec.timestamps, np.array(numbers) / 30, atol=1e-4)
    assert rec.meta.extra["drops"] == [{"before_frame": 3, "count": 2, "cause": "camera"}]


NO_REALSENSE = "import pyrealsense2 as rs, types; rs.context = lambda: types.SimpleNamespace(query_devices=lambda: [])"


def test_source_realsense_without_a_camera_says_so_and_plays_the_demo(tmp_path):
    """What a user without a camera sees: one line within a few seconds, then the demo plays
    (pyrealsense2's search is made to find nothing, so that this holds with a camera attached).
    With ``--midi`` on a machine without an ALSA sequencer (as this one), one more line, and the
    app plays on."""
    t0 = time.monotonic()
    app = AppProcess(["--source", "realsense", "--port", free_port(), "--no-local-sound", "--midi"],
                     tmp_path / "app.log", prelude=NO_REALSENSE)
    try:
        app.url(60)
        assert wait_for(lambda: "playing recording" in app.log(), 30)
        lines = app.log().splitlines()
        said = [line for line in lines if "RealSense" in line]
        assert said == ["app: warning: no RealSense camera found (no device attached); playing the demo recording"]
        assert time.monotonic() - t0 < 30
        if not os.path.exists("/dev/snd/seq"):
            midi = [line for line in lines if "MIDI" in line or "ALSA" in line]
            assert len(midi) == 1 and midi[0].startswith("app: warning: no MIDI output: this machine has no "
                                                         "ALSA sequencer") and midi[0].endswith("playing on without MIDI")
    finally:
        app.stop(signal.SIGTERM, timeout=20)
    assert app.proc.returncode == 0, app.log()


def test_recording_from_a_realsense_that_is_not_there_is_an_error(tmp_path):
    """With --record the fallback would record the demo as if it were a take: one line, exit
    status 2, and no recording folder."""
    take = tmp_path / "take"
    r = subprocess.run([sys.executable, "-c", f"{NO_REALSENSE}\nimport sys\nfrom app.__main__ import main\n"
                        "sys.exit(main(sys.argv[1:]))", "--source", "realsense", "--record", str(take),
                        "--port", str(free_port()), "--no-local-sound"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        "python -m app: error: no RealSense camera found (no device attached)"], r.stderr
    assert not take.exists()


def test_the_fake_uses_the_real_modules_calls():
    """What the source calls on the fake exists in pyrealsense2, with these arguments."""
    import pyrealsense2 as rs

    cfg = rs.config()
    cfg.enable_stream(rs.stream.depth, 640, 480, rs.format.z16, 30)       # the overloads used
    cfg.enable_stream(rs.stream.depth)
    cfg.enable_device("0123")
    for name in ("name", "serial_number", "product_line"):
        assert hasattr(rs.camera_info, name)
    for cls, methods in ((rs.pipeline, ("start", "stop", "wait_for_frames", "poll_for_frames")),
                         (rs.pipeline_profile, ("get_device", "get_stream")),
                         (rs.device, ("supports", "get_info", "first_depth_sensor")),
                         (rs.depth_sensor, ("get_depth_scale",)),
                         (rs.stream_profile, ("as_video_stream_profile",)),
                         (rs.video_stream_profile, ("get_intrinsics",)),
                         (rs.composite_frame, ("get_depth_frame",)),
                         (rs.frame, ("get_data", "get_frame_number", "get_timestamp"))):
        assert all(hasattr(cls, m) for m in methods), cls
    assert {"fx", "fy", "ppx", "ppy", "width", "height"} <= set(dir(rs.intrinsics))
