"""The instrument's web page (viser): the tracked hand, the water, the oscillators and controls.

The scene is in the depth camera's frame (X right, Y up, Z toward the viewer, metres): the
fitted hand model and the hand's point cloud float over a pool of water lying below them, and
five oscillators sit on the water on an arc, one per finger; each lights up and ripples the
water when its note plays. The panel holds the sound button and note log (both from
:mod:`app.browser_audio`), the finger meters and the calibration's prompt (:mod:`app.meters`),
the status (frame rate, the tracker's fit, the estimated hand length, stage times, source,
outputs), and tabs for playing (sound, volume, sensitivity, Calibrate fingers, Recalibrate), the
source, and what the scene shows.

Everything is shared by all tabs (viser's server-level GUI and scene); a tab only sets its own
camera when it connects, so opening, closing or reloading one disturbs nothing else.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import trimesh

from .browser_audio import feed_html, sound_button_html
from .config import NOTE_NAMES, AppConfig
from .instrument import Instrument
from .messages import one_line
from .meters import meters_html
from .process import rss_mb

log = logging.getLogger("app")

FINGER_COLORS = ((228, 26, 28), (255, 127, 0), (230, 190, 20), (77, 175, 74), (55, 126, 184))
SKIN = (225, 185, 155)
WATER = (28, 96, 178)
#: the pool: its centre in the camera frame, its side (m) and the height exaggeration
POOL_CENTER = np.array([0.0, -0.2, -0.55])
POOL_SIDE = 0.5
HEIGHT_GAIN = 3.0
#: local pool (x, y, height) -> camera frame: x -> x, y -> -z (away from the camera), h -> y
POOL_WXYZ = (math.cos(-math.pi / 4), math.sin(-math.pi / 4), 0.0, 0.0)
POOL_R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def pool_to_camera(p: np.ndarray) -> np.ndarray:
    """Pool coordinates (x, y, height) in units of the pool's side -> camera frame (m)."""
    return POOL_CENTER + POOL_SIDE * (np.asarray(p, float) @ POOL_R.T)


def md_escape(text: str) -> str:
    """``text`` shown as it is in markdown (paths and messages hold _ and *)."""
    return "".join("\\" + c if c in "\\`*_[]<>|~" else c for c in str(text))


def fit_text(fit) -> str:
    """The tracker's fit for the status line: " · fit ok", or both terms when it is off (or
    the share of the hand the model leaves out, when that is what fails: Fit.holds)."""
    if fit is None or not np.isfinite(fit.data_to_model_mm):
        return ""
    if fit.holds():
        return " · fit ok"
    if fit.ok:
        return f" · fit off: {100 * fit.unexplained:.0f} % of the hand unexplained"
    return (f" · fit off: data to model {fit.data_to_model_mm:.1f} mm, "
            f"model to data {100 * fit.model_to_data:.0f} %")


def shape_text(snap) -> str:
    """The hand's estimated length (wrist to middle fingertip) for the status line."""
    if not snap.hand_length_mm:
        return "hand length: -"
    how = {"model": "the model's; not estimated yet", "estimating": "estimating",
           "settled": "estimated"}[snap.shape_state]
    return f"hand length **{snap.hand_length_mm:.0f} mm** ({how})"


class InstrumentUI:
    """Builds the page on ``server`` and keeps it up to date from ``instrument``.

    Parameters
    ----------
    server : viser.ViserServer
    instrument : Instrument
    config : AppConfig
    sources : dict label -> source spec, for the source dropdown
    initial : the label of the source playing at start
    wav_paths : the five samples, for the browsers
    """

    def __init__(self, server, instrument: Instrument, config: AppConfig, sources: dict[str, str],
                 initial: str, wav_paths: list, loop: bool = True):
        self.server, self.instrument, self.config = server, instrument, config
        self.sources = sources
        self._last_frames = -1
        self._last_notes = -1
        self._last_messages = -1
        self._last_meters = ""
        self._last_status = 0.0
        self._started = time.monotonic()
        self._stop = False
        self._build_scene()
        self._build_panel(initial, wav_paths, loop)

    # ---- scene
    def _build_scene(self) -> None:
        s = self.server.scene
        s.set_up_direction("+y")
        cam = self.server.initial_camera
        cam.position = (0.13, 0.2, -0.1)
        cam.look_at = (0.0, -0.1, -0.55)
        # dim environment, a low sun: the ripples show in the shading
        s.configure_environment_map(environment_intensity=0.2)
        s.configure_default_lights(True, cast_shadow=False)
        s.add_light_directional("/sun", intensity=3.5, position=(0.5, 0.35, -0.3))
        s.add_camera_frustum("/depth_camera", fov=math.radians(45), aspect=4 / 3, scale=0.015,
                             color=(120, 120, 120), wxyz=(0.0, 0.0, 1.0, 0.0))
        water = self.instrument.water
        self.water_mesh = s.add_mesh_simple(
            "/water/surface", water.vertices(HEIGHT_GAIN), water.faces, color=WATER,
            side="double", wxyz=POOL_WXYZ, position=tuple(POOL_CENTER), scale=POOL_SIDE,
            cast_shadow=False, receive_shadow=False)
        ball = trimesh.creation.icosphere(subdivisions=2, radius=0.011)
        self.oscillators = []
        for i in range(5):
            x, y = water.positions[i]
            self.oscillators.append(s.add_mesh_simple(
                f"/water/oscillator_{i}", ball.vertices, ball.faces, color=self._dim(i),
                position=tuple(pool_to_camera([x, y, 0.0])), cast_shadow=False))
            s.add_label(f"/water/oscillator_{i}/label", NOTE_NAMES[i], position=(0.0, 0.025, 0.0))
        model = self.instrument.snapshot().model
        faces = model.skin.faces if model is not None else np.zeros((1, 3), np.uint32)
        verts = np.zeros((int(faces.max()) + 1, 3), np.float32)
        self.hand_mesh = s.add_mesh_simple("/hand/mesh", verts, faces, color=SKIN, visible=False)
        self._faces_model = model
        self.points = s.add_point_cloud("/hand/points", np.zeros((1, 3), np.float32),
                                        colors=(70, 150, 240), point_size=0.002, visible=False,
                                        precision="float32")

    @staticmethod
    def _dim(i: int) -> tuple[int, int, int]:
        return tuple(int(0.35 * c + 0.65 * 40) for c in FINGER_COLORS[i])

    # ---- panel
    def _build_panel(self, initial: str, wav_paths: list, loop: bool) -> None:
        g, inst = self.server.gui, self.instrument
        g.configure_theme(control_width="large", dark_mode=False)
        g.add_markdown("**Water oscillator**: flex one finger quickly to play its note "
                       "(thumb C, index D, middle E, ring G, pinky A).")
        g.add_html(sound_button_html(wav_paths))
        self.feed = g.add_html(feed_html([], inst.sound_on, inst.volume, self.config.ui.log_lines))
        self.meters = g.add_html(self._meters_html())
        self.status = g.add_markdown("starting ...")
        self.messages = g.add_markdown("")
        tabs = g.add_tab_group()
        with tabs.add_tab("Play"):
            self.sound = g.add_checkbox("Sound", inst.sound_on,
                                        hint="Notes on this machine and in every tab")
            self.volume = g.add_slider("Volume", 0.0, 1.0, 0.05, inst.volume)
            lo, hi = self.config.gestures.sensitivity_range
            self.sensitivity = g.add_slider("Sensitivity", lo, hi, 0.05, inst.sensitivity,
                                            hint="Higher: smaller, slower flexions play")
            self.threshold = g.add_markdown(self._threshold_text())
            self.calibrate = g.add_button(
                "Calibrate fingers", hint="Open the hand, then flex each finger once: sets each "
                "finger's range and threshold for this session")
            self.cancel = g.add_button("Cancel calibration", visible=False)
            self.recalibrate = g.add_button(
                "Recalibrate", hint="Estimate the hand's size anew (another player's hand)")
        with tabs.add_tab("Source"):
            self.source = g.add_dropdown("Source", list(self.sources), initial_value=initial)
            self.source_note = g.add_markdown(
                "Camera: an OAK-D (if attached). Recordings play at their own frame rate.")
        with tabs.add_tab("View"):
            self.show_mesh = g.add_checkbox("Hand model", True)
            self.show_points = g.add_checkbox("Point cloud", True)
            self.show_water = g.add_checkbox("Water", True)

        @self.sound.on_update
        def _(_event) -> None:
            inst.set_sound(self.sound.value)
            log.info("sound %s", "on" if self.sound.value else "off")
            self._push_feed()

        @self.volume.on_update
        def _(_event) -> None:
            inst.set_volume(self.volume.value)
            log.info("volume %.2f", inst.volume)
            self._push_feed()

        @self.sensitivity.on_update
        def _(_event) -> None:
            self.set_sensitivity(self.sensitivity.value)

        @self.calibrate.on_click
        def _(_event) -> None:
            log.info("calibrating the fingers")
            inst.request("calibrate")

        @self.cancel.on_click
        def _(_event) -> None:
            inst.request("cancel")

        @self.recalibrate.on_click
        def _(_event) -> None:
            log.info("recalibrating the hand's size")
            inst.request("recalibrate")

        @self.source.on_update
        def _(_event) -> None:
            spec = self.sources[self.source.value]
            log.info("source: %s", self.source.value)
            inst.request_source(spec)

        @self.show_water.on_update
        def _(_event) -> None:
            self.water_mesh.visible = self.show_water.value

    def set_sensitivity(self, value: float) -> None:
        """The sensitivity slider moved: the instrument's thresholds, the text and a log line."""
        inst = self.instrument
        inst.set_sensitivity(value)
        self.threshold.content = self._threshold_text()
        log.info("sensitivity %.2f (thresholds %s mm)", inst.sensitivity,
                 " ".join(f"{x:.0f}" for x in inst.threshold_mm))

    def _threshold_text(self) -> str:
        mm = self.instrument.threshold_mm
        each = ", ".join(f"{NOTE_NAMES[i]} {mm[i]:.0f}" for i in range(len(mm)))
        return (f"A note plays when a fingertip moves toward the palm within "
                f"{self.config.gestures.window_s * 1000:.0f} ms by (mm): **{each}**.")

    def _meters_html(self) -> str:
        fingers, inst = self.instrument.fingers, self.instrument
        levels = inst.snapshot().levels
        flashing = time.monotonic() - inst.flashes < self.config.calibration.flash_s
        cal = fingers.calibrator
        return meters_html(levels, fingers.threshold_levels, flashing, fingers.ranges.calibrated,
                           cal.step if cal is not None else "", fingers.prompt())

    def _push_feed(self) -> None:
        inst = self.instrument
        self.feed.content = feed_html(inst.recent_notes(), inst.sound_on, inst.volume,
                                      self.config.ui.log_lines)

    # ---- updates
    def update(self, dt: float) -> None:
        """One refresh: water, oscillators, hand, note log, status."""
        inst = self.instrument
        inst.step_water(dt)
        snap = inst.snapshot()
        with self.server.atomic():
            if self.show_water.value:
                self.water_mesh.vertices = inst.water.vertices(HEIGHT_GAIN).astype(np.float32)
            for i, h in enumerate(self.oscillators):
                glow = float(inst.water.glow[i])
                base, lit = np.array(self._dim(i), float), np.array(FINGER_COLORS[i], float)
                h.color = tuple(int(v) for v in base + glow * (np.minimum(lit * 1.25, 255) - base))
                h.scale = 1.0 + 1.2 * glow
            if snap.frames != self._last_frames:
                self._last_frames = snap.frames
                self._update_hand(snap)
        if inst.note_count != self._last_notes:
            self._last_notes = inst.note_count
            self._push_feed()
        if inst.messages.seq != self._last_messages:
            self._last_messages = inst.messages.seq
            self.messages.content = self._messages_text()
        meters = self._meters_html()
        if meters != self._last_meters:
            self._last_meters = meters
            self.meters.content = meters
            calibrating = inst.fingers.calibrating
            if self.cancel.visible != calibrating:
                self.cancel.visible, self.calibrate.visible = calibrating, not calibrating
            text = self._threshold_text()
            if text != self.threshold.content:
                self.threshold.content = text
        now = time.monotonic()
        if now - self._last_status > 0.5 or not inst.running:
            self._last_status = now
            self.status.content = self._status_text(snap)

    def _update_hand(self, snap) -> None:
        found = snap.hand_found and snap.pose is not None and snap.model is not None
        if found:
            if snap.model is not self._faces_model:       # another hand (side): new faces
                self._faces_model = snap.model
                self.hand_mesh.faces = snap.model.skin.faces.astype(np.uint32)
            self.hand_mesh.vertices = snap.model.posed_vertices(snap.pose).astype(np.float32)
        self.hand_mesh.visible = found and self.show_mesh.value
        pts = snap.points
        if found and pts is not None and len(pts):
            step = max(1, int(math.ceil(len(pts) / self.config.ui.max_points)))
            self.points.points = np.asarray(pts[::step], np.float32)
            self.points.visible = self.show_points.value
        else:
            self.points.visible = False

    def _status_text(self, snap) -> str:
        inst = self.instrument
        t = snap.timing_ms
        stages = " · ".join(f"{k} {t[k]:.0f}" for k in ("detect", "parse", "fingertips", "pose")
                            if k in t)
        hand = "hand tracked" if snap.hand_found else "no hand"
        status = snap.status if inst.running else "stopped: the playing thread is not running"
        clients = len(self.server.get_clients())
        lines = [f"**{snap.fps:.1f} fps** · {hand}{fit_text(snap.fit)} · {md_escape(status)}",
                 shape_text(snap),
                 f"tracker ms: {stages or '-'} · total {t.get('total', 0):.0f}",
                 f"source: {md_escape(snap.source)} · {clients} tab{'s' if clients != 1 else ''} open"
                 + (f" · {snap.dropped} frames dropped by the source" if snap.dropped else "")]
        outs = inst.outputs
        if outs.names:
            lat = outs.latency_ms()
            lines.append("out: " + " · ".join(md_escape(n) for n in outs.names)
                         + (f" · frame to note {lat['median']:.0f} ms (sd {lat['sd']:.0f})" if lat else ""))
        if inst.recorder is not None:
            lines.append(md_escape(inst.recorder.status().text()))
        return "  \n".join(lines)

    def _messages_text(self) -> str:
        shown = self.instrument.messages.recent(self.config.ui.messages_shown)
        marks = {"info": "·", "warning": "⚠", "error": "✖"}
        return "  \n".join(f"{marks.get(m.level, '·')} {time.strftime('%H:%M:%S', time.localtime(m.t))} "
                            f"{md_escape(m.line())}" for m in shown)

    def stats_line(self) -> str:
        """One line of figures for ``--stats`` (parsed by :mod:`app.soak`)."""
        inst, snap = self.instrument, self.instrument.snapshot()
        lat = inst.outputs.latency_ms()
        latency = "" if lat is None else (f", frame to note median {lat['median']:.1f} ms sd {lat['sd']:.1f} "
                                          f"p90 {lat['p90']:.1f} over {lat['notes']} notes")
        return (f"stats: up {time.monotonic() - self._started:.1f} s, {snap.fps:.1f} fps, "
                f"{inst.frames_played} frames, {inst.note_count} notes, {inst.errors} errors, "
                f"{len(self.server.get_clients())} tabs, rss {rss_mb():.1f} MB{latency}")

    def run(self, stats_every: float | None = None) -> None:
        """Refresh at ``update_hz`` until :meth:`close` (or Ctrl-C); log :meth:`stats_line`
        every ``stats_every`` seconds if given."""
        period = 1.0 / self.config.ui.update_hz
        last = next_stats = time.monotonic()
        while not self._stop:
            now = time.monotonic()
            try:
                self.update(now - last)
            except Exception as e:  # noqa: BLE001 - a failed refresh must not stop the app
                self.instrument.messages.report("warning", f"refreshing the page failed: {one_line(e)}")
            if stats_every and now >= next_stats:
                next_stats = now + stats_every
                log.info("%s", self.stats_line())
            last = now
            time.sleep(max(0.0, period - (time.monotonic() - now)))

    def close(self) -> None:
        self._stop = True
