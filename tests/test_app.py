"""The instrument's parts: water, sounds, sources, recording, the engine, the page and the CLI."""

import logging
import subprocess
import sys
import time
import wave
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from app.browser_audio import LoggedNote, feed_html, sound_button_html
from app.config import AppConfig, SourceConfig, WaterConfig
from app.camera import find_cameras
from app.instrument import Instrument
from app.serve import free_port
from app.sound import LocalSound, load_samples, sound_paths
from app.sources import DEMO_RECORDING, RecordingSource, SourceError, SyntheticSource, fit_depth, open_source
from app.water import WaterSurface
from tracker.camera import Intrinsics, backproject, project
from tracker.model import FINGERS

from .conftest import ROOT
from .fakes import (FakeQueue, FakeTracker, camera_frames, oak_intrinsics, plate_with_mixed_ring, wait_for,
                    write_recording)


# --------------------------------------------------------------------------- water

def test_water_is_stable_at_any_frame_interval():
    w = WaterSurface()
    for i in range(5):
        w.strike(i, 1.0)
    peak = np.abs(w.u).max()
    e0 = w.energy()
    for dt in (1 / 60, 0.5, 10.0, 1e-4, 3.0, 0.1):
        n = w.step(dt)
        assert n >= 1 and np.isfinite(w.u).all()
        assert np.abs(w.u).max() <= peak * 1.01
    for _ in range(200):
        w.step(0.2)
    assert w.energy() < 0.01 * e0          # damped: the ripples die out
    assert w.step(float("nan")) == 0 and w.step(-1) == 0


def test_water_substeps_satisfy_cfl():
    c = WaterConfig()
    w = WaterSurface(c)
    assert c.wave_speed * w.max_substep / w.h <= 1 / np.sqrt(2)
    assert w.step(0.2) == int(np.ceil(0.2 / w.max_substep))
    assert w.step(100.0) == int(np.ceil(c.max_step_s / w.max_substep))     # capped


def test_strike_ripples_at_its_oscillator_with_its_velocity():
    w = WaterSurface()
    w.strike(2, 0.5)
    k = np.unravel_index(np.argmax(w.u), w.u.shape)
    assert np.allclose([w.x[k], w.y[k]], w.positions[2], atol=w.h)
    assert w.u.max() == pytest.approx(0.5 * w.config.strike_height, rel=0.1)
    assert w.glow[2] == 0.5 and w.glow[[0, 1, 3, 4]].max() == 0
    w.step(0.2)
    assert w.glow[2] < 0.5
    loud = WaterSurface()
    loud.strike(2, 1.0)
    assert loud.u.max() > w.u.max()


def test_oscillators_follow_the_hand():
    right, left = WaterSurface(hand="right").positions, WaterSurface(hand="left").positions
    assert right[0, 0] > 0 > right[4, 0]            # thumb on +x as the camera sees a right hand
    assert np.allclose(left, right[::-1])
    assert WaterSurface().faces.max() == WaterConfig().n ** 2 - 1


# --------------------------------------------------------------------------- sounds

def test_five_sounds_at_44k1():
    paths = sound_paths()
    assert len(paths) == 5
    for p, f in zip(paths, FINGERS):
        assert f in p.name
        with wave.open(str(p)) as w:
            assert (w.getframerate(), w.getnchannels(), w.getsampwidth()) == (44100, 1, 2)
            assert 0.5 < w.getnframes() / 44100 < 2.0
        assert p.stat().st_size < 200_000
    samples = load_samples()
    assert all(0.5 < np.abs(s).max() <= 1.0 for s in samples)


def test_make_sounds_reproduces_the_committed_files(tmp_path):
    res = subprocess.run([sys.executable, "scripts/make_sounds.py", "--out", tmp_path], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    for p in sound_paths():
        assert (tmp_path / p.name).read_bytes() == p.read_bytes()


def test_no_sound_device_is_a_warning_not_a_crash(monkeypatch, caplog):
    import sounddevice as sd

    def no_device(**kw):
        raise sd.PortAudioError("Error querying device -1")

    monkeypatch.setattr(sd, "check_output_settings", no_device)
    with caplog.at_level(logging.WARNING, logger="app"):
        s = LocalSound(load_samples())
    assert not s.available and "device" in s.reason
    assert [r.levelname for r in caplog.records] == ["WARNING"]
    assert "no sound output device" in caplog.records[0].getMessage()
    assert s.play(0, 1.0) is False
    s.close()


def test_local_sound_mixes_notes_in_the_callback(monkeypatch):
    import sounddevice as sd

    class FakeStream:
        def __init__(self, **kw):
            self.callback = kw["callback"]

        def start(self):
            pass

        stop = close = start

    monkeypatch.setattr(sd, "check_output_settings", lambda **kw: None)
    monkeypatch.setattr(sd, "OutputStream", FakeStream)
    samples = [np.full(1000, 0.1 * (i + 1), np.float32) for i in range(5)]
    s = LocalSound(samples)
    assert s.available
    s.volume = 1.0
    assert s.play(0, 1.0) and s.play(1, 0.5)
    out = np.zeros((512, 1), np.float32)
    s._stream.callback(out, 512, None, None)
    assert out[0, 0] == pytest.approx(0.1 + 0.1)
    s.muted = True
    assert not s.play(2, 1.0)


# --------------------------------------------------------------------------- sources

def no_camera(monkeypatch):
    """depthai's and pyrealsense2's device searches report nothing attached, as on a machine
    without a camera (the tests below then mean the same with one attached)."""
    import depthai as dai
    import pyrealsense2 as rs

    monkeypatch.setattr(dai.Device, "getAllAvailableDevices", staticmethod(lambda: []))
    monkeypatch.setattr(rs, "context", lambda: SimpleNamespace(query_devices=lambda: []))


def test_the_camera_search_is_bounded(monkeypatch):
    import depthai as dai

    t0 = time.monotonic()
    assert isinstance(find_cameras(3.0), list)      # whatever is attached here
    assert time.monotonic() - t0 < 3.5
    no_camera(monkeypatch)
    with pytest.raises(SourceError, match=r"no OAK-D camera found \(no device attached\)"):
        open_source("camera")

    def hang():
        time.sleep(30)

    monkeypatch.setattr(dai.Device, "getAllAvailableDevices", staticmethod(hang))
    t0 = time.monotonic()
    assert find_cameras(0.5) == []
    assert time.monotonic() - t0 < 1.5
    with pytest.raises(SourceError, match=r"no OAK-D camera found \(the device search did not finish"):
        open_source("camera", config=SourceConfig(camera_search_s=0.5))


def test_default_source_falls_back_to_the_demo_recording(monkeypatch):
    no_camera(monkeypatch)
    t0 = time.monotonic()
    src = open_source(None, config=SourceConfig(camera_search_s=1.0))
    assert time.monotonic() - t0 < 5
    assert src.kind == "recording" and src.path == DEMO_RECORDING
    assert (src.intrinsics.width, src.intrinsics.height) == (320, 240)
    assert len(src.reader) > 90 and src.reader.meta.extra["notes"]
    size = sum(p.stat().st_size for p in DEMO_RECORDING.rglob("*") if p.is_file())
    assert size < 1.5e6


def test_camera_source_reads_a_device_queue():
    from app.camera import CameraSource

    queue = FakeQueue(camera_frames([7, 8]))
    cam = CameraSource(queue, oak_intrinsics, "OAK-D camera FAKE")
    assert (cam.intrinsics.width, cam.intrinsics.height) == (320, 240)
    first = cam.read()                                  # both queued frames at once
    assert [r.data[0, 0] for r in first.delivered] == [607, 608] and first.t == pytest.approx(1 / 30, abs=1e-5)
    assert all(r.data.shape == (400, 640) and r.data.dtype == np.uint16 and r.unit_mm == 1.0
               and r.intrinsics == oak_intrinsics(640, 400) for r in first.delivered)
    _, K2 = fit_depth(np.zeros((400, 640), np.float32), oak_intrinsics(640, 400), 320, 240)
    assert first.depth_mm.shape == (240, 320) and np.all(first.depth_mm == 608) and cam.intrinsics == K2
    queue.messages = camera_frames([11])                # the device queue lost 9 and 10
    later = cam.read()
    assert later.delivered[0].dropped_before == 2 and cam.dropped == 2 and later.index == 1
    assert later.t == pytest.approx(4 / 30, abs=1e-5)
    with pytest.raises(SourceError, match=r"the OAK-D camera sent no frame for 2 s \(unplugged\?\)"):
        cam.read()
    queue.fail = RuntimeError("Communication exception (X_LINK_ERROR)")
    with pytest.raises(SourceError, match=r"the OAK-D camera stopped \(Communication exception \(X_LINK_ERROR\)\)"):
        cam.read()
    closed = []
    CameraSource(FakeQueue(), oak_intrinsics, "x", on_close=lambda: closed.append(1)).close()
    assert closed == [1]


def test_bad_recording_paths_are_one_line_errors(tmp_path):
    with pytest.raises(SourceError, match="does not exist"):
        RecordingSource(tmp_path / "nope")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("x")
    with pytest.raises(SourceError, match="not a recording"):
        RecordingSource(tmp_path / "notes")
    (tmp_path / "file.png").write_bytes(b"x")
    with pytest.raises(SourceError, match="not a folder"):
        RecordingSource(tmp_path / "file.png")


def test_recording_loops_or_stops(tmp_path):
    rec = write_recording(tmp_path / "r", n=4)
    once = RecordingSource(rec, loop=False)
    frames = [once.read() for _ in range(4)]
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert once.read() is None and once.read() is None and once.ended
    looping = RecordingSource(rec, loop=True)
    ts = [looping.read().t for _ in range(10)]
    assert np.all(np.diff(ts) > 0)                  # time keeps running across the loop
    assert ts[4] == pytest.approx(4 / 30)


def test_recordings_of_other_sizes_are_fitted(tmp_path):
    big = Intrinsics(570.0, 570.0, 319.5, 239.5, 640, 480)
    src = RecordingSource(write_recording(tmp_path / "big", n=2, K=big))
    f = src.read()
    assert f.depth_mm.shape == (240, 320) and src.intrinsics == big.scaled(320, 240)


def test_fit_depth_crops_and_scales_consistently():
    Kw = Intrinsics(400.0, 400.0, 320.0, 200.0, 640, 400)      # 16:10, like the OAK-D
    depth = np.zeros((400, 640), np.float32)
    p = np.array([0.05, -0.03, -0.6])
    u, v = np.round(project(p, Kw)).astype(int)
    depth[v - 3:v + 4, u - 3:u + 4] = 600.0
    out, K2 = fit_depth(depth, Kw, 320, 240)
    assert out.shape == (240, 320) and (K2.width, K2.height) == (320, 240)
    assert K2.fx / K2.fy == pytest.approx(1.0, rel=1e-3)     # 533 x 400 crop: almost 4:3
    u2, v2 = project(p, K2)
    assert out[int(round(v2)), int(round(u2))] == 600.0
    q = backproject(np.array(u2), np.array(v2), np.array(0.6), K2)
    assert np.allclose(q, p, atol=2e-3)


def test_fit_depth_drops_mixed_readings_at_the_cameras_resolution():
    # a ToF camera's 512 x 424 frame is cropped and resized by nearest neighbour, which keeps
    # single mixed readings as they are: they are dropped at 512 x 384 first, where each is a
    # single pixel between a near and a far surface (the app's tracker is then told so)
    from tracker.clean import between_surfaces
    from tracker.config import CleanConfig

    K = Intrinsics(365.0, 365.0, 255.5, 211.5, 512, 424)
    depth, ring = plate_with_mixed_ring((424, 512), (100, 300, 150, 350), far=1500.0, mixed=1000.0)
    out, K2 = fit_depth(depth, K, 320, 240)
    assert (K2.width, K2.height) == (320, 240)
    assert not np.any((out > 610.0) & (out < 1490.0))         # no mixed reading left
    assert np.sum(np.abs(out - 600.0) < 10.0) > 0.9 * 200 * 200 * (320 / 512) ** 2
    plain = cv2.resize(depth[20:404], (320, 240), interpolation=cv2.INTER_NEAREST)
    assert np.sum((plain > 610.0) & (plain < 1490.0)) > 100      # what the resize alone keeps
    # a 320 x 240 frame is judged as it is
    small = depth[::2, ::2][:240, :320].copy()
    assert between_surfaces(small, 10.0, CleanConfig().between_share).any()


def test_fit_depth_bins_a_camera_twice_the_size_as_the_tracker_does():
    # a 640 x 480 camera (the SR305): the app's 320 x 240 frames are the tracker's own
    # reduction of the full frame, so live and recorded frames are tracked alike
    from tracker.clean import reduce_depth

    K = Intrinsics(476.0, 476.0, 319.5, 239.5, 640, 480)
    rng = np.random.default_rng(0)
    depth = np.full((480, 640), 1500.0, np.float32)
    depth[100:380, 150:500] = 600.0
    depth += rng.standard_normal(depth.shape).astype(np.float32) * 1.5
    out, K2 = fit_depth(depth, K, 320, 240)
    assert (K2.width, K2.height, K2.fx) == (320, 240, 238.0)
    assert np.array_equal(out, reduce_depth(depth, 2, K.fx))
    assert abs(out[60:180, 90:240].std() / (1.5 / 2) - 1.0) < 0.1  # four readings a pixel: sigma / 2
    p = np.array([0.02, 0.01, -0.6])
    u2, v2 = project(p, K2)
    assert abs(out[int(round(v2)), int(round(u2))] - 600.0) < 5.0


def test_synthetic_source_renders_a_noisy_hand():
    src = SyntheticSource()
    try:
        a, b = src.read(), src.read()
        assert a.depth_mm.shape == (240, 320) and (a.depth_mm > 0).mean() > 0.05
        assert b.t == pytest.approx(1 / 30) and b.truth is not None
    finally:
        src.close()


# --------------------------------------------------------------------------- the engine

def test_a_recording_that_ends_stops_cleanly(tmp_path):
    rec = write_recording(tmp_path / "r", n=6)
    opened, trackers = [], []

    def opener(spec):
        opened.append(spec)
        return RecordingSource(spec, loop=False)

    def factory(K, hand, shape=None):
        trackers.append(FakeTracker(K, hand))
        return trackers[-1]

    inst = Instrument(AppConfig(), opener, tracker_factory=factory)
    inst.start(RecordingSource(rec, loop=False))
    assert wait_for(lambda: inst.snapshot().status.startswith("ended"))
    assert inst.snapshot().frames == 6 and inst._thread.is_alive()
    assert [t.frames for t in trackers] == [6]
    inst.request_source(str(rec))                   # choosing it again plays it again ...
    assert wait_for(lambda: len(trackers) == 2 and trackers[1].frames == 6
                    and inst.snapshot().status.startswith("ended"))
    assert opened == [str(rec)]                     # ... from its first frame, every frame once
    assert inst.snapshot().frames == 6 and [t.frames for t in trackers] == [6, 6]
    inst.stop()
    assert not inst._thread.is_alive()


def test_a_looping_recording_keeps_playing(tmp_path):
    rec = write_recording(tmp_path / "r", n=3)
    trackers = []
    inst = Instrument(AppConfig(), lambda spec: None,
                      tracker_factory=lambda K, hand, shape=None: trackers.append(FakeTracker(K, hand)) or trackers[-1])
    inst.start(RecordingSource(rec, loop=True))
    assert wait_for(lambda: inst.snapshot().frames >= 8)
    assert inst.snapshot().status == "playing"
    inst.stop()


def test_notes_reach_sound_water_feed_and_listeners():
    from app.performance import melody

    perf = melody()
    played = []
    sound = SimpleNamespace(play=lambda i, v: played.append(i), close=lambda: None, muted=False, volume=1.0)
    inst = Instrument(AppConfig(), lambda spec: None, local_sound=sound,
                      tracker_factory=lambda K, hand, shape=None: FakeTracker(K, hand, perf))
    heard = []
    inst.listeners.append(heard.append)
    src = SyntheticSource(noise=False)
    inst.start(src)
    assert wait_for(lambda: inst.note_count >= 3, timeout=60)
    inst.set_sound(False)
    n_played = len(played)
    assert wait_for(lambda: inst.note_count >= 4, timeout=60)
    inst.stop()
    assert [n.finger for n in heard[:3]] == [e.finger for e in perf.expected[:3]]
    assert len(played) == n_played                 # sound off: nothing more played here
    inst.step_water(0.05)
    assert inst.water.glow.max() > 0 and np.abs(inst.water.u).max() > 0
    html = feed_html(inst.recent_notes(), inst.sound_on, inst.volume)
    assert f'data-seq="{inst.note_count}"' in html and 'data-sound="0"' in html


def test_an_unavailable_source_keeps_the_current_one(tmp_path):
    rec = write_recording(tmp_path / "r", n=3)

    def opener(spec):
        raise SourceError("no OAK-D camera found (no device attached)")

    inst = Instrument(AppConfig(), opener, tracker_factory=lambda K, hand, shape=None: FakeTracker(K, hand))
    inst.start(RecordingSource(rec, loop=True))
    assert wait_for(lambda: inst.snapshot().frames > 2)
    inst.request_source("camera")
    assert wait_for(lambda: "still playing" in inst.snapshot().status)
    frames = inst.snapshot().frames
    assert wait_for(lambda: inst.snapshot().frames > frames + 2)
    inst.stop()


# --------------------------------------------------------------------------- the page

def test_page_builds_and_updates_without_a_browser():
    import viser

    from app.performance import melody
    from app.ui import InstrumentUI

    perf = melody()
    inst = Instrument(AppConfig(), lambda spec: None,
                      tracker_factory=lambda K, hand, shape=None: FakeTracker(K, hand, perf))
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        assert server.get_host() == "127.0.0.1"
        inst.start(SyntheticSource(noise=False))
        assert wait_for(lambda: inst.snapshot().model is not None)
        ui = InstrumentUI(server, inst, AppConfig(), {"synthetic hand": "synthetic"},
                          "synthetic hand", sound_paths())
        assert wait_for(lambda: inst.note_count >= 1, timeout=60)
        for _ in range(5):
            ui.update(0.05)
        assert ui.hand_mesh.visible and ui.hand_mesh.vertices.shape[1] == 3
        assert 'class="wo-note"' in ui.feed.content
        assert "fps" in ui.status.content and "hand length **190 mm** (the model's" in ui.status.content
        import importlib.util

        spec = importlib.util.spec_from_file_location("latency", ROOT / "scripts" / "measure_note_latency.py")
        latency = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(latency)
        (fps, median, sd, p90, n), = latency.STATS.findall(ui.stats_line())   # what the script reads
        assert int(n) >= 1 and 0 < float(median) < 1000
        assert ui.meters.content.count('class="wo-meter"') == 5 and 'data-threshold="0.400"' in ui.meters.content
        assert ui.calibrate.visible and not ui.cancel.visible and ui.recalibrate.label == "Recalibrate"
        inst.request("calibrate")
        assert wait_for(lambda: inst.fingers.calibrating)
        ui.update(0.05)
        assert 'data-step="open"' in ui.meters.content and ui.cancel.visible and not ui.calibrate.visible
        inst.request("cancel")
        assert wait_for(lambda: not inst.fingers.calibrating)
        ui.update(0.05)
        assert "calibration cancelled" in ui.meters.content and ui.calibrate.visible
        ui.set_sensitivity(2.0)                          # the slider's handler
        assert "C5 20, D5 20, E5 20, G5 20, A5 20" in ui.threshold.content
        ui.update(0.05)
        assert 'data-threshold="0.200"' in ui.meters.content
    finally:
        inst.stop()
        server.stop()


def test_browser_audio_html_runs_no_script():
    html = sound_button_html(sound_paths())
    assert "<script" not in html.lower()
    assert html.count('data-s') >= 5 and 'onclick="' in html and "AudioContext" in html
    notes = [LoggedNote(i + 1, i % 5, 0.5, 0.5, time.time()) for i in range(3)]
    feed = feed_html(notes, True, 0.8)
    assert 'data-seq="3"' in feed and 'data-events="1:0:0.500,2:1:0.500,3:2:0.500"' in feed
    assert feed.count('class="wo-note"') == 3
