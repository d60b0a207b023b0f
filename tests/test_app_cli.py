"""``python -m app`` as a user runs it: help, one-line errors, serving, ports, signals."""

import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

from app.process import AppProcess
from app.serve import free_port
from .conftest import ROOT, one_line_error
from .fakes import write_recording

#: depthai's device search made to report no device (or to hang), so that these tests mean the
#: same on a machine with an OAK-D attached
NO_DEVICE = "import depthai as dai; dai.Device.getAllAvailableDevices = staticmethod(lambda: [])"
SLOW_SEARCH = ("import depthai as dai, sys, time\n"
               "def search():\n    print('searching', file=sys.stderr, flush=True); time.sleep(60)\n"
               "dai.Device.getAllAvailableDevices = staticmethod(search)")


def run_app(*args, timeout=60, patch: str = ""):
    """``python -m app ARGS``; with ``patch``, that code runs first in the same process."""
    cmd = [sys.executable, "-m", "app", *map(str, args)] if not patch else \
        [sys.executable, "-c", f"{patch}\nimport sys\nfrom app.__main__ import main\nsys.exit(main(sys.argv[1:]))",
         *map(str, args)]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_help():
    res = run_app("--help")
    assert res.returncode == 0
    for word in ("--source", "--host", "--port", "--record", "--loop", "127.0.0.1", "8080", "--midi",
                 "--midi-channel", "--osc", "realsense", "Water Oscillator"):
        assert word in res.stdout


def test_cli_errors_are_one_line(tmp_path):
    one_line_error(run_app("--source", tmp_path / "nope"), "nope", "does not exist")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("x")
    one_line_error(run_app("--source", tmp_path / "notes"), "not a recording")
    one_line_error(run_app("--source", "synthetic", "--record", tmp_path / "notes"), "not empty")
    assert (tmp_path / "notes" / "a.txt").read_text() == "x"
    one_line_error(run_app("--port", "0"), "--port")
    one_line_error(run_app("--midi-channel", "17"), "--midi-channel must be 1..16, got 17")
    one_line_error(run_app("--osc", "localhost"), "--osc must be HOST:PORT", "'localhost'")
    one_line_error(run_app("--osc", "no-such-host.invalid:9000"), "--osc no-such-host.invalid:9000",
                   "not a known host name or address")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "meta.json").write_text("{oops")
    one_line_error(run_app("--source", tmp_path / "bad"), "meta.json", "malformed")


def test_no_camera_attached_is_a_one_line_error_in_bounded_time():
    t0 = time.monotonic()
    one_line_error(run_app("--source", "camera", patch=NO_DEVICE), "no OAK-D camera found (no device attached)")
    assert time.monotonic() - t0 < 20


@pytest.mark.parametrize("host, why", [("192.0.2.1", "not an address of this machine"),
                                       ("999.1.1.1", "not a known host name or address")])
def test_a_host_that_cannot_be_served_is_one_line_at_once(tmp_path, host, why):
    rec = write_recording(tmp_path / "r")
    t0 = time.monotonic()
    res = run_app("--source", rec, "--host", host, "--no-local-sound", timeout=30)
    one_line_error(res, f"cannot serve the page: {host}", why)
    assert time.monotonic() - t0 < 15


def test_a_port_in_use_moves_to_the_next_free_one(tmp_path):
    rec = write_recording(tmp_path / "r")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with AppProcess(["--source", rec, "--port", port, "--no-local-sound"], tmp_path / "app.log") as app:
            url = app.url()
            served = int(url.rsplit(":", 1)[1])
            assert served != port and port < served < port + 20
            assert f"port {port} is in use; serving on port {served} instead" in app.log()
            with urllib.request.urlopen(url, timeout=20) as page:
                assert page.status == 200 and b"<html" in page.read().lower()
        assert app.proc.returncode == 0, app.log()


def test_every_interface_prints_the_addresses_to_open(tmp_path):
    from app.serve import local_ipv4_addresses

    rec = write_recording(tmp_path / "r")
    port = free_port()
    with AppProcess(["--source", rec, "--host", "0.0.0.0", "--port", port, "--no-local-sound"],
                    tmp_path / "app.log") as app:
        assert app.url() == f"http://127.0.0.1:{port}"
        log = app.log()
    for address in local_ipv4_addresses():
        assert f"http://{address}:{port}" in log
    assert "reachable from other machines at" in log or all(a.startswith("127.") for a in local_ipv4_addresses())


def test_ctrl_c_during_the_camera_search_is_one_line(tmp_path):
    cmd = [sys.executable, "-c", f"{SLOW_SEARCH}\nimport sys\nfrom app.__main__ import main\n"
           "sys.exit(main(sys.argv[1:]))", "--source", "camera"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    t0 = time.monotonic()
    line = proc.stderr.readline()
    assert line.strip() == "searching", line
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert time.monotonic() - t0 < 15
    assert "Traceback" not in err, err
    assert proc.returncode == 130 and err.strip().splitlines() == ["python -m app: interrupted"], err
