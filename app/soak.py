"""``python -m app soak``: the app under load for a while, with browser tabs coming and going.

Runs ``python -m app --source SOURCE --stats 10`` as a child process and opens up to ``--tabs``
headless Chromium tabs on its page (:mod:`app.browser`). Each tab enables sound, lives a random
time, reports how many notes it played, and is replaced by a new one. The tabs stand for users
on other machines: the browser renders at the lowest CPU priority (``--browser-nice``; its
renderer and GPU processes) in small windows, so that on a small machine the frame rate measured
is the app's, not what is left of it after ten tabs of software-rendered WebGL. At the end it prints the
frame rate (per stats interval: median, minimum, first and last third), the app's memory (RSS)
at the start (after the warm-up) and the end, the notes played, and every error seen: the
app's warnings and errors, its error count, uncaught errors in the pages. It passes when the
memory grew by at most ``--max-growth-mb``, nothing went wrong, and the frame rate of the last
third is within ``--fps-tolerance`` of the first third's.

Example: ``python -m app soak --minutes 20 --tabs 10 --json soak.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .browser import BrowserNotFound, find_chromium, launch
from .process import AppExited, AppProcess
from .serve import free_port

PROG = "python -m app soak"
STATS_RE = re.compile(r"app: stats: up ([\d.]+) s, ([\d.]+) fps, (\d+) frames, (\d+) notes, (\d+) errors, "
                      r"(\d+) tabs, rss ([\d.]+) MB")
PROBLEM_RE = re.compile(r"^app: (warning|error): |Traceback", re.M)


@dataclass
class Sample:
    """One ``--stats`` line of the app."""

    t: float                    # the app's time since it served its page (s)
    fps: float
    frames: int
    notes: int
    errors: int
    tabs: int
    rss_mb: float


@dataclass
class SoakResult:
    """Everything the soak measured; ``passed`` and ``reasons`` say how it ended."""

    minutes: float
    source: str
    max_tabs: int
    tabs_opened: int = 0
    tabs_closed: int = 0
    tabs_loaded: int = 0            # of the closed ones, those that showed the page
    notes_in_tabs: int = 0
    page_errors: list[str] = field(default_factory=list)
    app_problems: list[str] = field(default_factory=list)
    samples: list[Sample] = field(default_factory=list)
    exit_status: int | None = None
    passed: bool = False
    reasons: list[str] = field(default_factory=list)

    def figures(self, warmup_s: float) -> "Figures | None":
        """The figures of the stats lines after the warm-up; None with fewer than 3 of them."""
        after = [x for x in self.samples if x.t >= warmup_s]
        if len(after) < 3:
            return None
        rates = [(b.frames - a.frames) / (b.t - a.t) for a, b in zip(after, after[1:]) if b.t > a.t]
        third = max(1, len(rates) // 3)
        tabs = [x.tabs for x in after]
        return Figures(
            fps_median=statistics.median(rates), fps_min=min(rates), fps_max=max(rates),
            fps_first_third=statistics.median(rates[:third]), fps_last_third=statistics.median(rates[-third:]),
            rss_start=after[0].rss_mb, rss_end=after[-1].rss_mb, rss_peak=max(x.rss_mb for x in after),
            rss_served=self.samples[0].rss_mb, tabs_mean=statistics.mean(tabs), tabs_min=min(tabs),
            tabs_max=max(tabs), frames=after[-1].frames, notes=after[-1].notes, errors=after[-1].errors)


@dataclass
class Figures:
    """What the soak reports, from the app's stats lines after the warm-up."""

    fps_median: float           # frames per second over each 10 s interval
    fps_min: float
    fps_max: float
    fps_first_third: float      # medians of the first and the last third of the intervals
    fps_last_third: float
    rss_start: float            # MB, at the end of the warm-up
    rss_end: float
    rss_peak: float
    rss_served: float           # MB, when the app had just served its page
    tabs_mean: float            # tabs connected to the app
    tabs_min: int
    tabs_max: int
    frames: int                 # at the end
    notes: int
    errors: int


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=20.0, help="how long (default 20)")
    p.add_argument("--tabs", type=int, default=10, help="tabs open at once, each replaced when it closes (default 10)")
    p.add_argument("--source", default="synthetic", help="the app's --source (default synthetic)")
    p.add_argument("--port", type=int, default=0, help="the app's port (default: a free one)")
    p.add_argument("--tab-life", type=float, nargs=2, default=(60.0, 240.0), metavar=("MIN", "MAX"),
                   help="a tab lives a random time between these (s; default 60 240)")
    p.add_argument("--warmup", type=float, default=60.0,
                   help="memory and frame rate are measured from this many seconds on (default 60)")
    p.add_argument("--max-growth-mb", type=float, default=30.0)
    p.add_argument("--fps-tolerance", type=float, default=0.1,
                   help="the last third's median frame rate may be this share below the first third's")
    p.add_argument("--browser-nice", type=int, default=19,
                   help="CPU niceness of the browser's processes (default 19, the lowest priority; 0 leaves them)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--log", help="keep the app's log here (default: a temporary file)")
    p.add_argument("--json", help="write every figure and sample to this file")
    args = p.parse_args(argv)
    if not args.minutes > 0 or args.tabs < 1 or not 0 < args.tab_life[0] <= args.tab_life[1]:
        p.error("--minutes must be positive, --tabs at least 1, and 0 < MIN <= MAX for --tab-life")
    if args.warmup >= args.minutes * 60:
        p.error(f"--warmup ({args.warmup:g} s) must be shorter than the soak ({args.minutes:g} min)")
    for option, path in (("--json", args.json), ("--log", args.log)):
        if path and not Path(path).resolve().parent.is_dir():
            p.error(f"{option} {path}: folder {Path(path).parent} does not exist")   # not after 20 min
    return args


def renice_descendants(niceness: int, root: int | None = None, spare: int | None = None,
                       only: tuple[str, ...] = ("--type=renderer", "--type=gpu-process")) -> int:
    """Set the niceness of every thread of the processes below ``root`` (this one) whose command
    line holds one of ``only`` (Chromium's renderers and GPU process: the browser process, which
    answers playwright, keeps its priority), except ``spare`` and what is below it (the app);
    Linux only. Returns how many threads were set (Chromium starts new ones with every tab)."""
    if not niceness:
        return 0
    root = os.getpid() if root is None else root
    parent = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            parent[int(stat.parent.name)] = int(fields[1])
        except (OSError, IndexError, ValueError):
            continue
    set_threads = 0
    for pid in parent:
        up, seen = parent.get(pid), 0
        while up not in (None, 0, 1, root, spare) and seen < 64:
            up, seen = parent.get(up), seen + 1
        if up != root or pid == spare:
            continue
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        if not any(flag in cmdline for flag in only):
            continue
        for task in Path(f"/proc/{pid}/task").glob("[0-9]*"):
            try:
                if os.getpriority(os.PRIO_PROCESS, int(task.name)) != niceness:
                    os.setpriority(os.PRIO_PROCESS, int(task.name), niceness)
                    set_threads += 1
            except (OSError, ValueError):
                continue                # the thread ended, or is not ours to change
    return set_threads


class _Tab:
    """A browser tab on the page; it enables sound once the page has loaded.

    A browser busy loading or rendering is slow to answer: a call that times out is tried
    again later and is no error. Any other problem is counted in ``errors`` and never raises,
    so the soak goes on.
    """

    def __init__(self, browser, url: str, dies_at: float, errors: list[str]):
        self.errors, self.dies_at, self.loaded = errors, dies_at, False
        self.page = browser.new_page(viewport={"width": 480, "height": 360})
        self.page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
        self._try("opening a tab", lambda: self.page.goto(url, wait_until="commit"))

    def _try(self, what: str, fn):
        """``fn()``, or None when it timed out or failed (a failure is counted)."""
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        try:
            return fn()
        except PlaywrightTimeout:
            return None
        except Exception as e:  # noqa: BLE001 - see the class docstring
            self.errors.append(f"{what}: {' '.join(str(e).split())[:200]}")
            return None

    def poll(self) -> None:
        """Enable sound once the page shows its button (as a user would, once)."""
        if not self.loaded and self._try("loading a tab", lambda: self.page.wait_for_selector(
                "#wo-sound-btn", timeout=2_000)):
            self.loaded = self._try("enabling sound in a tab", lambda: self.page.click(
                "#wo-sound-btn", timeout=10_000) or True) or False

    def close(self) -> int | None:
        """Close it; the notes it played (None when it never loaded or did not answer)."""
        played = None
        if self.loaded:
            played = self._try("reading a tab", lambda: self.page.get_attribute(
                "#wo-sound-btn", "data-played", timeout=5_000))
        self._try("closing a tab", self.page.close)
        return int(played) if played and played.isdigit() else None


def soak(args: argparse.Namespace, say=print) -> SoakResult:
    """Run the soak described by ``args``; progress lines go to ``say``."""
    from playwright.sync_api import sync_playwright

    chromium = find_chromium()
    rng = random.Random(args.seed)
    result = SoakResult(args.minutes, args.source, args.tabs)
    if args.log:
        log_path = Path(args.log)
    else:
        fd, name = tempfile.mkstemp(prefix="app-soak-", suffix=".log")
        os.close(fd)
        log_path = Path(name)
    port = args.port or free_port()
    app = AppProcess(["--source", args.source, "--port", port, "--no-local-sound", "--stats", "10"], log_path)
    try:
        url = app.url()
        t0 = time.monotonic()
        end = t0 + args.minutes * 60
        say(f"soak: the app serves {url} (log {log_path}); {args.minutes:g} min, up to {args.tabs} tabs")
        with sync_playwright() as pw:
            browser = launch(pw, chromium)
            tabs: list[_Tab] = []
            next_report, rounds = t0 + 60, 0
            while time.monotonic() < end:
                now, rounds = time.monotonic(), rounds + 1
                for tab in [t for t in tabs if t.dies_at <= now]:
                    tabs.remove(tab)
                    _close_tab(tab, result)
                if len(tabs) < args.tabs:
                    tabs.append(_Tab(browser, url, now + rng.uniform(*args.tab_life), result.page_errors))
                    result.tabs_opened += 1
                waiting = [t for t in tabs if not t.loaded]
                if waiting:                 # one a round: a busy browser answers slowly
                    waiting[rounds % len(waiting)].poll()
                renice_descendants(args.browser_nice, spare=app.pid)
                if app.proc.poll() is not None:
                    raise AppExited(f"the app exited ({app.proc.returncode}) during the soak")
                if now >= next_report:
                    next_report += 60
                    samples = _samples(app.log())
                    last = samples[-1] if samples else None
                    say(f"soak: {(now - t0) / 60:.0f} min: {len(tabs)} tabs open, {result.tabs_opened} opened"
                        + (f"; app {last.fps:.1f} fps, {last.tabs} tabs connected, {last.notes} notes, "
                           f"rss {last.rss_mb:.1f} MB" if last else ""))
                time.sleep(rng.uniform(0.2, 1.0))
            for tab in tabs:
                _close_tab(tab, result)
            browser.close()
    finally:
        result.exit_status = app.stop()
    log = app.log()
    result.samples = _samples(log)
    result.app_problems = [line for line in log.splitlines() if PROBLEM_RE.search(line)]
    _judge(result, args)
    return result


def _close_tab(tab: _Tab, result: SoakResult) -> None:
    result.tabs_loaded += tab.loaded
    result.notes_in_tabs += tab.close() or 0
    result.tabs_closed += 1


def _samples(log: str) -> list[Sample]:
    """The stats lines of the app's log."""
    out = []
    for m in STATS_RE.finditer(log):
        t, fps, frames, notes, errors, tabs, rss = m.groups()
        out.append(Sample(float(t), float(fps), int(frames), int(notes), int(errors), int(tabs), float(rss)))
    return out


def _judge(r: SoakResult, args: argparse.Namespace) -> None:
    reasons = []
    f = r.figures(args.warmup)
    if f is None:
        reasons.append(f"fewer than 3 stats lines of the app after the warm-up of {args.warmup:g} s")
    else:
        if f.rss_end - f.rss_start > args.max_growth_mb:
            reasons.append(f"memory grew by {f.rss_end - f.rss_start:.1f} MB (more than {args.max_growth_mb:g})")
        if f.fps_last_third < (1 - args.fps_tolerance) * f.fps_first_third:
            reasons.append(f"the frame rate fell from {f.fps_first_third:.1f} to {f.fps_last_third:.1f} fps")
        if f.errors:
            reasons.append(f"the app counted {f.errors} errors")
    if r.app_problems:
        reasons.append(f"{len(r.app_problems)} warning or error lines in the app's log")
    if r.page_errors:
        reasons.append(f"{len(r.page_errors)} errors in the pages")
    if r.exit_status != 0:
        reasons.append(f"the app exited with status {r.exit_status}")
    r.reasons, r.passed = reasons, not reasons


def report(r: SoakResult, warmup_s: float) -> list[str]:
    """The summary, one figure a line."""
    lines = [f"soak: {r.minutes:g} min on the {r.source} source, up to {r.max_tabs} tabs at once: "
             f"{r.tabs_opened} opened, {r.tabs_closed} closed, {r.tabs_loaded} of those loaded the page"]
    f = r.figures(warmup_s)
    if f is not None:
        lines += [
            f"soak: tabs connected to the app (stats lines after {warmup_s:g} s): mean {f.tabs_mean:.1f}, "
            f"min {f.tabs_min}, max {f.tabs_max}",
            f"soak: frames per second (10 s intervals after {warmup_s:g} s): median {f.fps_median:.1f}, "
            f"min {f.fps_min:.1f}, max {f.fps_max:.1f}; first third {f.fps_first_third:.1f}, "
            f"last third {f.fps_last_third:.1f}",
            f"soak: memory (RSS): {f.rss_start:.1f} MB at {warmup_s:g} s, {f.rss_end:.1f} MB at the end: "
            f"{f.rss_end - f.rss_start:+.1f} MB (largest {f.rss_peak:.1f} MB; {f.rss_served:.1f} MB when "
            "the page was served)",
            f"soak: notes: {f.notes} played by the instrument ({f.frames} frames tracked), "
            f"{r.notes_in_tabs} played in the tabs (summed over the tabs)",
        ]
    lines.append(f"soak: errors: {f.errors if f else '?'} counted by the app, {len(r.app_problems)} warning "
                 f"or error lines in its log, {len(r.page_errors)} in the pages; exit status {r.exit_status}")
    lines += [f"soak:   {x}" for x in (r.app_problems + r.page_errors)[:10]]
    lines.append("soak: PASS" if r.passed else "soak: FAIL: " + "; ".join(r.reasons))
    return lines


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        result = soak(args)
    except (BrowserNotFound, AppExited, TimeoutError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    for line in report(result, args.warmup):
        print(line)
    if args.json:
        figures = result.figures(args.warmup)
        Path(args.json).write_text(json.dumps({**asdict(result), "warmup_s": args.warmup,
                                               "figures": asdict(figures) if figures else None}, indent=1) + "\n")
    return 0 if result.passed else 1
