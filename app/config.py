"""Every tunable constant of the instrument, in one place (lengths in metres, times in seconds).

Each part takes its own section (:class:`GestureConfig`, :class:`WaterConfig`, ...);
:class:`AppConfig` gathers them. The gesture defaults were tuned with
``python -m app.gestures bench`` on the real tracker (see the README).
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: the five notes, one per finger (a major pentatonic scale), as MIDI numbers
NOTE_NAMES = ("C5", "D5", "E5", "G5", "A5")
NOTE_MIDI = (72, 74, 76, 79, 81)


@dataclass(frozen=True)
class GestureConfig:
    """The per-finger sudden-flexion recognizer (:mod:`app.gestures`)."""

    #: the flexion is the fingertip's displacement toward the palm over this window, which
    #: spans at least min_window_frames frame intervals when frames are slow
    window_s: float = 0.15
    min_window_frames: int = 3
    #: ... and the fingertip's fastest closing speed between two frames since the start of the
    #: rise must be at least this (m/s): slow flexions play nothing. This speed, the strike
    #: speed and the full-velocity speed scale with a finger's calibrated threshold (relative
    #: to threshold_m): a hand that flexes less also flexes slower
    min_speed_mps: float = 0.25
    #: displacement (along the finger's flexion direction, hand frame) that fires a note, at
    #: sensitivity 1; the threshold is this divided by the sensitivity
    threshold_m: float = 0.04
    #: a flexion starts from a finger within this of straight (flexion 0); a bent finger's
    #: tracking jitters, so rises from there play nothing
    start_open_m: float = 0.04
    #: the frame before the firing one must already have risen this share of the threshold
    #: (a one-frame spike of the tracker fires nothing)
    confirm_fraction: float = 0.4
    #: what fires a note: "distance" (the flexion rose by the threshold), "speed" (it rose by
    #: strike_fraction of it and closes at strike_speed_mps or faster, both divided by the
    #: sensitivity; or it rose by the whole threshold) or "peak" (it rose by strike_fraction of
    #: it and its closing speed just peaked). The gesture benchmark compares them: "speed"
    #: plays about 12 ms earlier than "distance", at its peak speed, with the same precision
    #: and recall (README, Gestures)
    fire_on: str = "speed"
    strike_fraction: float = 0.5
    strike_speed_mps: float = 0.5
    #: another fingertip moving (in 3D, hand frame, over the window) more than this share of
    #: the firing finger's displacement, and more than others_floor_m, means a grasp, a bad
    #: hand frame or a neighbour dragged along by a flexion that just played
    others_ratio: float = 0.8
    others_floor_m: float = 0.02
    #: a fingertip closer than this to another finger (its tip or last two joints) may be
    #: that finger's, mislabelled: no note
    min_tip_separation_m: float = 0.018
    #: a palm moving faster than this is a tracking failure, and one turning faster than this
    #: drags the fingers' tracking (the model lags the turn and folds a finger to explain it:
    #: three false notes in the gesture benchmark's fast turns at scale 1.15): no notes for a
    #: while. The tracked palm of a still hand turns at up to about 75 deg/s
    max_palm_speed_mps: float = 1.0
    max_palm_turn_dps: float = 100.0
    palm_holdoff_s: float = 0.3
    #: after a note the finger re-arms once it has come back this share of its flexion ...
    rearm_fraction: float = 0.5
    #: ... or after this long bent (it still needs a new sudden flexion to fire)
    rearm_timeout_s: float = 2.5
    #: shortest time between two notes of one finger
    refractory_s: float = 0.15
    #: the closing speed (m/s) that gives velocity 1, and the quietest velocity of a note
    velocity_full_mps: float = 1.6
    velocity_min: float = 0.2
    #: how much trajectory is kept, and a frame gap longer than this restarts it
    history_s: float = 0.6
    max_gap_s: float = 0.3
    #: fingertips farther than this from the palm centre are tracking errors (m)
    max_tip_distance_m: float = 0.25
    #: which fingertips: "auto" (detected when present, else the fitted model's), "model"
    #: or "detected"
    tip_source: str = "auto"
    #: the sensitivity slider's range and default
    sensitivity: float = 1.0
    sensitivity_range: tuple[float, float] = (0.5, 2.0)


@dataclass(frozen=True)
class CalibrationConfig:
    """The meters' ranges and the calibration flow of the page (:mod:`app.calibration`)."""

    #: before calibrating, each finger's meter spans its open level (0) to this flexion (m)
    default_range_m: float = 0.1
    #: step 1: the open hand is watched for this long (s, the source's clock); each finger's
    #: open level is this percentile of its flexion then (a finger that moves does not count)
    open_s: float = 1.5
    open_percentile: float = 25.0
    #: step 2: a finger counts as flexed once it rose this far above its open level, more
    #: than any other finger, and came back half way; fingers not flexed within flex_timeout_s
    #: keep the range they had
    min_range_m: float = 0.02
    flex_timeout_s: float = 30.0
    #: the calibrated threshold is this share of a finger's range, kept within the bounds (m)
    threshold_fraction: float = 0.4
    threshold_range_m: tuple[float, float] = (0.02, 0.07)
    #: a note's flash on its meter lasts this long (s)
    flash_s: float = 0.35


@dataclass(frozen=True)
class MidiConfig:
    """MIDI out (:mod:`app.midi`)."""

    #: the virtual output port ``--midi`` opens
    virtual_name: str = "Water Oscillator"
    #: the first finger's (the thumb's) control change; the others follow (20 to 24)
    cc_first: int = 20
    #: the channel unless --midi-channel says otherwise (1 to 16)
    channel: int = 1


@dataclass(frozen=True)
class WaterConfig:
    """The water surface: a damped 2D wave equation on a square grid (:mod:`app.water`)."""

    #: grid points per side and the side of the square pool (m, display units)
    n: int = 56
    size: float = 1.0
    #: wave speed (m/s) and damping rate (1/s)
    wave_speed: float = 0.45
    damping: float = 0.6
    #: extra damping near the rim (1/s) over this share of the pool, so waves fade, not bounce
    rim_damping: float = 6.0
    rim_width: float = 0.08
    #: CFL safety factor (explicit scheme stable for c dt / h < 1 / sqrt(2))
    cfl: float = 0.5
    #: longest time advanced in one call (s); longer frame gaps are dropped, not simulated
    max_step_s: float = 0.25
    #: a note of velocity 1 raises the surface this much, in a bump of this radius (m)
    strike_height: float = 0.1
    strike_radius: float = 0.05
    #: the oscillators sit on an arc of this radius (centred at (0, arc_center_y)), bulging
    #: toward -y
    arc_radius: float = 0.36
    arc_center_y: float = 0.2
    arc_span_deg: float = 120.0
    #: an oscillator's glow after a strike fades with this time constant (s)
    glow_decay_s: float = 0.8


@dataclass(frozen=True)
class SoundConfig:
    """Sound on this machine (sounddevice) and in the browser (:mod:`app.sound`)."""

    samplerate: int = 44100
    #: output block size of the local stream (frames) and its latency hint
    blocksize: int = 512
    latency: str = "low"
    #: at most this many notes sound at once (the oldest stops)
    max_voices: int = 12
    volume: float = 0.8


@dataclass(frozen=True)
class SourceConfig:
    """Depth sources (:mod:`app.sources`)."""

    #: the tracker's resolution; every source is cropped and scaled to it
    width: int = 320
    height: int = 240
    #: the OAK-D device search and connection must finish within these (s)
    camera_search_s: float = 3.0
    camera_connect_s: float = 15.0
    #: depth size requested from the OAK-D (aligned to its colour camera)
    camera_size: tuple[int, int] = (640, 400)
    camera_fps: float = 30.0
    #: the device's depth queue holds this many frames (not blocking: beyond it the oldest are
    #: dropped, and counted); each read takes them all, tracks the newest, records every one
    camera_queue: int = 8
    #: no frame for this long (s) is a failure of the camera (unplugged?)
    camera_frame_timeout_s: float = 2.0
    #: the synthetic hand's frame rate (virtual time per frame)
    synthetic_fps: float = 30.0
    #: the RealSense search and start must finish within these (s); its depth stream's size
    #: and rate (D400 and SR300/SR305 both give 640 x 480 at 30 fps)
    realsense_search_s: float = 3.0
    realsense_connect_s: float = 10.0
    realsense_size: tuple[int, int] = (640, 480)
    realsense_fps: int = 30


@dataclass(frozen=True)
class RecordConfig:
    """``--record`` (:mod:`app.recorder`)."""

    #: frames waiting for the writer thread (about a second of camera frames); a frame that
    #: finds the queue full is dropped and counted
    queue_frames: int = 32
    #: meta.json (with the drop count) is rewritten this often while recording (s)
    meta_every_s: float = 1.0
    #: stopping waits this long for the queued frames to be written (s)
    close_timeout_s: float = 30.0


@dataclass(frozen=True)
class PlayerConfig:
    """The playing thread (:mod:`app.instrument`): what it does when something fails."""

    #: this many failed frames in a row (reading, tracking or recognizing) give up: a failing
    #: tracker is rebuilt once, then the source is replaced by the next fallback
    max_failures_in_a_row: int = 5
    #: pause after a failed frame (s), so that a source failing at once does not spin
    failure_pause_s: float = 0.1
    #: the sources tried, in order, when one keeps failing (never one that failed already
    #: since the user last chose a source)
    fallback_sources: tuple[str, ...] = ("demo", "synthetic")
    #: messages kept for the page (the newest are shown)
    messages_kept: int = 50


@dataclass(frozen=True)
class UIConfig:
    """The viser page (:mod:`app.ui`)."""

    #: scene updates per second pushed to the browsers
    update_hz: float = 15.0
    #: notes shown in the note log
    log_lines: int = 12
    #: the hand point cloud is thinned to at most this many points
    max_points: int = 2500
    #: the browser feed keeps the last notes for late pollers
    feed_length: int = 16
    #: the newest messages (failures, source changes, the recording) shown under the status
    messages_shown: int = 5
    #: a port in use moves the page to the next free one, at most this many ports on
    port_tries: int = 20
    #: the host name given with --host must resolve within this (s)
    resolve_timeout_s: float = 3.0


@dataclass(frozen=True)
class AppConfig:
    """All sections together."""

    gestures: GestureConfig = field(default_factory=GestureConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    midi: MidiConfig = field(default_factory=MidiConfig)
    water: WaterConfig = field(default_factory=WaterConfig)
    sound: SoundConfig = field(default_factory=SoundConfig)
    sources: SourceConfig = field(default_factory=SourceConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    player: PlayerConfig = field(default_factory=PlayerConfig)
    ui: UIConfig = field(default_factory=UIConfig)
