"""``python -m app``: the water-oscillator instrument in the browser (see ``--help``).

Every error is one line on stderr and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("DEPTHAI_LEVEL", "error")

PROG = "python -m app"
EPILOG = """\
sources:
  (default)     an OAK-D camera if one is attached, else a RealSense, else the bundled demo
                recording (assets/demo), else the synthetic hand
  camera        an OAK-D through depthai; fails with a message when none is attached
  realsense     an Intel RealSense (D400 series, SR300/SR305) through pyrealsense2; when none
                is attached, one line says so and the demo recording plays (with --record,
                it is an error)
  synthetic     a virtual hand playing a melody, tracked like a real one
  demo          the bundled demo recording
  PATH          a recording folder (meta.json + depth/, see docs/conventions.md)

examples:
  python -m app                                  # then open http://127.0.0.1:8080
  python -m app --source synthetic --port 8090
  python -m app --source out/grasp --no-loop
  python -m app --source camera --record out/my-take
  python -m app --midi --osc 127.0.0.1:9000      # notes and flexions to other programs
  python -m app --host 0.0.0.0                   # reachable from other machines
  python -m app soak --minutes 20 --tabs 10      # the load test (python -m app soak --help)
"""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = _Parser(prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG,
                description="Play the virtual water-oscillator in the browser by flexing single "
                            "fingers in front of a depth camera.")
    p.add_argument("--source", metavar="camera|realsense|synthetic|demo|PATH", default=None,
                   help="where the depth frames come from (default: an OAK-D, else a RealSense, "
                        "else demo, else synthetic)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve the page on (default 127.0.0.1, this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port of the page (default 8080)")
    p.add_argument("--record", metavar="DIR",
                   help="also write the frames played to a new recording folder DIR")
    p.add_argument("--loop", action=argparse.BooleanOptionalAction, default=True,
                   help="play a recording again when it ends (default: --loop)")
    p.add_argument("--hand", choices=("right", "left"), default=None,
                   help="the hand that plays (default: a recording's own, else right)")
    p.add_argument("--midi", nargs="?", const="virtual", default=None, metavar="PORT",
                   help="send the notes and flexions as MIDI: to a new virtual output port "
                        "'Water Oscillator', or to the existing output PORT")
    p.add_argument("--midi-channel", type=int, default=1, metavar="1-16",
                   help="the MIDI channel (default 1)")
    p.add_argument("--osc", metavar="HOST:PORT",
                   help="send the notes, flexions and hand as OSC over UDP (/wo/note, /wo/flex, "
                        "/wo/hand; see the README)")
    p.add_argument("--no-local-sound", action="store_true",
                   help="never play on this machine's sound device (the browser still plays)")
    p.add_argument("--stats", type=float, metavar="SECONDS", default=None,
                   help="log a line of figures (fps, frames, notes, errors, tabs, memory) this often")
    p.add_argument("-v", "--verbose", action="store_true", help="more log lines")
    args = p.parse_args(argv)
    if not 0 < args.port < 65536:
        p.error(f"--port must be 1..65535, got {args.port}")
    if args.stats is not None and not args.stats > 0:
        p.error(f"--stats must be a positive number of seconds, got {args.stats}")
    if not 1 <= args.midi_channel <= 16:
        p.error(f"--midi-channel must be 1..16, got {args.midi_channel}")
    if args.osc is not None:
        from .osc import parse_target

        try:
            args.osc = parse_target(args.osc)
        except ValueError as e:
            p.error(str(e))
    return args


def open_outputs(args: argparse.Namespace, config, log: logging.Logger):
    """The outputs asked for (:class:`app.outputs.Outputs`). A MIDI output that cannot be opened
    is one warning line, and the app goes on; an OSC host that does not resolve raises ValueError."""
    from .outputs import Outputs

    outs = []
    if args.osc is not None:
        from .osc import OscOut

        outs.append(OscOut(*args.osc, timeout=config.ui.resolve_timeout_s))
        log.info("OSC out to %s:%d (/wo/note, /wo/flex, /wo/hand)", *args.osc)
    if args.midi is not None:
        from .midi import MidiUnavailable, open_midi

        try:
            outs.append(open_midi(args.midi, args.midi_channel, config.midi))
            log.info("%s out: notes %s, flexions as CC %d to %d", outs[-1].name,
                     "C5 D5 E5 G5 A5", config.midi.cc_first, config.midi.cc_first + 4)
        except MidiUnavailable as e:
            log.warning("%s; playing on without MIDI", e)
    return Outputs(outs)


class _Format(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno < logging.WARNING else record.levelname.lower() + ": "
        return f"app: {level}{record.getMessage()}"


def _setup_logging(verbose: bool) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Format())
    log = logging.getLogger("app")
    log.handlers[:] = [handler]
    log.setLevel(logging.DEBUG if verbose else logging.INFO)
    log.propagate = False


class _Signals:
    """SIGINT (Ctrl-C) and SIGTERM: before the page runs they interrupt start-up; while it runs
    they ask it to stop; while stopping, the recording is being finished, so they wait."""

    def __init__(self) -> None:
        self.ui = None
        self.stopping = False
        self.received: int | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum, _frame) -> None:
        self.received = signum
        if self.stopping:
            logging.getLogger("app").warning("still stopping (finishing the recording); please wait")
        elif self.ui is None:
            raise KeyboardInterrupt
        else:
            self.stopping = True
            self.ui.close()


def main(argv: list[str] | None = None) -> int:
    """Run the app (or ``soak``); its exit status (0, 2 on an error, 130 / 143 when interrupted
    at start)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["soak"]:
        from .soak import main as soak

        return soak(argv[1:])
    args = parse_args(argv)
    _setup_logging(args.verbose)
    signals = _Signals()
    try:
        return _run(args, signals)
    except ModuleNotFoundError as e:
        from tracker.__main__ import report_missing_package

        report_missing_package(PROG, e)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 128 + (signals.received or signal.SIGINT)


def _run(args: argparse.Namespace, signals: _Signals) -> int:
    log = logging.getLogger("app")

    from .config import AppConfig
    from .recorder import check_record_folder
    from .serve import ServeError, check_serve
    from .sources import SourceError, open_source

    config = AppConfig()
    outputs = None
    try:
        if args.record:
            check_record_folder(args.record)
        # the address first: a bad host fails at once, before any camera search
        address = check_serve(args.host, args.port, config.ui.port_tries, config.ui.resolve_timeout_s)
        outputs = open_outputs(args, config, log)
        # a take asked of a camera that is not there is an error: recording the demo instead
        # would look like a take
        source = open_source(args.source, loop=args.loop, hand=args.hand, config=config.sources,
                             fall_back=not args.record)
    except ServeError as e:
        print(f"{PROG}: error: cannot serve the page: {e}", file=sys.stderr)
        return 2
    except (SourceError, ValueError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        if outputs is not None:
            outputs.close()
        return 2

    from .instrument import Instrument
    from .sound import LocalSound, load_samples, sound_paths
    from .ui import InstrumentUI

    try:
        wavs = sound_paths()
        local = LocalSound(load_samples(), config.sound, enabled=not args.no_local_sound)
    except (OSError, ValueError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        source.close()
        outputs.close()
        return 2

    choices = {"camera": "camera", "RealSense camera": "realsense", "demo recording": "demo",
               "synthetic hand": "synthetic"}
    initial = {"camera": "camera", "realsense": "RealSense camera",
               "synthetic": "synthetic hand"}.get(source.kind, "demo recording")
    if source.kind == "recording" and args.source not in (None, "demo"):
        initial = f"recording {args.source}"
        choices[initial] = args.source
    instrument = Instrument(config, lambda spec: open_source(spec, loop=args.loop, hand=args.hand,
                                                             config=config.sources),
                            local_sound=local, record=args.record, outputs=outputs)
    try:
        import viser

        server = viser.ViserServer(host=args.host, port=address.port, verbose=False)
    except Exception as e:  # noqa: BLE001 - any bind failure is one line
        print(f"{PROG}: error: cannot serve the page on {args.host}:{address.port} ({e})", file=sys.stderr)
        source.close()
        outputs.close()
        return 2
    ui = None
    try:
        port = server.get_port()
        if port != args.port:
            log.warning("port %d is in use; serving on port %d instead", args.port, port)
        instrument.start(source)
        ui = InstrumentUI(server, instrument, config, choices, initial, wavs, loop=args.loop)
        signals.ui = ui
        urls = address.urls if port == address.port else [u.rsplit(":", 1)[0] + f":{port}" for u in address.urls]
        log.info("open %s in a browser (Ctrl-C to stop)", urls[0])
        if len(urls) > 1:
            log.info("reachable from other machines at %s", ", ".join(urls[1:]))
        ui.run(args.stats)
    finally:
        signals.stopping = True
        if ui is not None:
            ui.close()
        instrument.stop()
        server.stop()
        log.info("stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
