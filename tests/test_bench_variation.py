"""The variation benchmark (tracker.bench_variation): its design, that each variation is really
applied, one tiny cell tracked end to end, and the CLI's errors."""

import subprocess
import sys

import numpy as np
import pytest

from tracker.bench_variation import (CELLS, FINGER_SPREAD, QUICK, TILT_DEG, Cell, print_variation,
                                     run_cell, shape_errors)
from tracker.model import ANGLE_INDEX, FINGER_ANGLE_INDEX, FINGERS, HandShape, load_table
from tracker.noise import camera_of
from tracker.synth import SEQUENCES, sequence_poses

from .conftest import ROOT, one_line_error


def test_cells_cover_every_variation_affordably():
    kinds = {}
    for c in CELLS:
        kinds.setdefault(c.kind, []).append(c)
    assert {c.sequence for c in kinds["nominal"]} == set(SEQUENCES)
    assert sorted({c.scale for c in kinds["scale"]}) == [0.8, 0.9, 1.1, 1.2]
    assert {c.noise for c in kinds["noise"]} == {"tof", "sr305"}
    builds = {(c.finger_radii, c.palm_width) for c in kinds["build"]}
    assert builds == {(1.2, 1.0), (0.85, 1.0), (1.0, 1.12), (1.0, 0.9)}    # thick, thin, wide, narrow
    assert all(c.table is None for c in CELLS if c.kind != "build")
    for kind in ("fingers", "left", "wrist", "tilt"):
        assert 2 <= len(kinds[kind]) <= 3, kind
    assert len(CELLS) == len(set(CELLS)) <= 40              # not the whole cross product
    assert set(QUICK) < set(CELLS) and {c.kind for c in QUICK} == set(kinds)
    for c in QUICK:                                          # each compared with its nominal
        assert Cell(c.sequence, "nominal") in QUICK


def _hand_pixels(cell: Cell, part: int | None = None) -> int:
    from tracker.model import HandModel
    from tracker.render import Renderer
    from tracker.synth import BACKGROUND_MM

    K = camera_of(cell.noise)
    with Renderer(K, HandModel(cell.shape, cell.table), background_mm=BACKGROUND_MM) as r:
        lab = r.render(cell.poses(1)[0], with_points=False).labels
    return int(((lab >= 1) & (lab <= 6)).sum()) if part is None else int((lab == part).sum())


def test_scale_and_noise_cells_change_the_rendered_hand():
    nominal = _hand_pixels(Cell("rotation", "nominal"))
    for s in (0.8, 1.2):
        assert _hand_pixels(Cell("rotation", "scale", scale=s)) / nominal == pytest.approx(s * s, rel=0.1)
    sr = _hand_pixels(Cell("rotation", "noise", noise="sr305"))
    assert sr / nominal == pytest.approx((476.007 / 285.0) ** 2, rel=0.1)   # its own camera


def test_build_cells_render_a_hand_the_model_does_not_describe():
    """Thicker or thinner fingers, a wider or narrower palm, at the model's lengths: the skin's
    widths change by about the factor; the joints (and so the truth) stay the model's."""
    from tracker.model import LABELS, HandModel

    fingers = [LABELS[f] for f in FINGERS[1:]]
    nominal = Cell("single-finger", "nominal")
    width = {k: sum(_hand_pixels(Cell("single-finger", "build", finger_radii=k), f) for f in fingers)
             / sum(_hand_pixels(nominal, f) for f in fingers) for k in (1.2, 0.85)}
    assert width[1.2] == pytest.approx(1.2, abs=0.08) and width[0.85] == pytest.approx(0.85, abs=0.08)
    for k in (1.12, 0.9):
        palm = _hand_pixels(Cell("single-finger", "build", palm_width=k), LABELS["palm"]) / \
            _hand_pixels(nominal, LABELS["palm"])
        assert palm == pytest.approx(k, abs=0.06), k
        angles = sequence_poses("rotation")[0].angles      # joints in the hand frame: the
        wide = HandModel(table=Cell("rotation", "build", palm_width=k).table).local_transforms(angles)[1]
        model = HandModel().local_transforms(angles)[1]     # palm's width moves them across only
        assert np.abs(wide[:, 1:] - model[:, 1:]).max() < 1e-9 and np.abs(wide[:, 0] - model[:, 0]).max() > 1e-3
    assert Cell("grasp", "build", finger_radii=0.85).label == "fingers thin -15%"


def test_finger_left_wrist_and_tilt_cells_apply_their_variation():
    t = load_table()
    shapes = [Cell("grasp", "fingers", seed=i).shape for i in range(3)]
    for sh in shapes:
        k = np.array([dict(sh.finger_scale)[f] for f in FINGERS])
        assert np.all(np.abs(k - 1) <= FINGER_SPREAD) and np.ptp(k) > 0.02
    assert shapes[0] == Cell("grasp", "fingers", seed=0).shape and shapes[0] != shapes[1]
    assert Cell("abduction", "left", hand="left").shape == HandShape(hand="left")

    base = sequence_poses("rotation")
    wrist = Cell("rotation", "wrist").poses()
    w = np.degrees([[p.angles[ANGLE_INDEX[n]] for n in ("wrist_flex", "wrist_dev")] for p in wrist])
    lo, hi = t.lower_deg[[ANGLE_INDEX["wrist_flex"], ANGLE_INDEX["wrist_dev"]]], \
        t.upper_deg[[ANGLE_INDEX["wrist_flex"], ANGLE_INDEX["wrist_dev"]]]
    assert np.all(w >= lo) and np.all(w <= hi) and np.ptp(w[:, 0]) > 60 and np.ptp(w[:, 1]) > 20
    assert np.allclose([p.angles[FINGER_ANGLE_INDEX] for p in wrist], [p.angles[FINGER_ANGLE_INDEX] for p in base])

    tilt = Cell("abduction", "tilt").poses()
    r = np.degrees([p.rotation for p in tilt]) - np.degrees([p.rotation for p in sequence_poses("abduction")])
    assert np.abs(r[:, :2]).max() == pytest.approx(TILT_DEG, abs=0.5) and np.abs(r[:, 2]).max() < 1e-9
    assert np.abs(np.degrees([p.rotation for p in tilt])[:, :2]).max() < 60      # the tracker's range
    assert len(Cell("grasp", "nominal").poses(7)) == 7


def test_shape_errors():
    truth = HandShape(scale=0.8, finger_scale=(("index", 1.05),))
    est = [None] * 30 + [HandShape(scale=0.84, finger_scale=(("index", 1.05),))] * 10
    e = shape_errors(est, truth)
    assert e["scale_error_pct"] == pytest.approx(5.0)
    assert e["finger_error_pct"] == pytest.approx(5.0) and e["worst_finger_error_pct"] == pytest.approx(5.0)
    assert shape_errors(est[:30], truth)["scale_error_pct"] is None


@pytest.mark.slow
def test_one_tiny_cell_end_to_end(capsys):
    run = run_cell(Cell("abduction", "scale", scale=0.9), frames=4)
    row = run.row
    for key in ("local_pose_error_deg", "wrist_error_deg", "global_within_3deg_pct", "fingertips_found_pct",
                "fit_pct", "true_shape", "estimated_shape", "scale_error_pct", "finger_error_pct"):
        assert key in row, key
    assert row["frames"] == 4 and row["camera"] == [320, 240] and row["true_shape"]["scale"] == 0.9
    assert row["scale_error_pct"] is None                      # scored from 1 s of tracking on
    assert 0 <= row["fit_pct"] <= 100 and len(run.local_deg) == len(run.scale) == 4
    assert row["local_pose_error_deg"] < 30
    row.update(paper_local_deg=2.28, nominal_local_deg=1.0, vs_nominal=row["local_pose_error_deg"])
    print_variation({"rows": [row], "frames": 4, "minutes": 0.1})
    out = capsys.readouterr().out
    assert "abduction" in out and "scale 0.9" in out


@pytest.mark.parametrize("args, words", [(["variation", "--frames", "1"], ["--frames", "at least 2"]),
                                         (["render", "--quick"], ["--quick", "variation"])])
def test_cli_errors(args, words):
    res = subprocess.run([sys.executable, "-m", "tracker", "bench", *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    one_line_error(res, *words)


def test_motion_cells_hold_what_the_benchmarks_lack():
    """``bench motions``: held gestures within the joint limits, the distances, turns and
    cameras the cells claim, and a clear error for an unknown gesture."""
    from tracker.bench_motions import CELLS as MOTION_CELLS
    from tracker.synth import GESTURES, gesture_poses

    table = load_table()
    lo, hi = np.radians(table.lower_deg), np.radians(table.upper_deg)
    for cell in MOTION_CELLS:
        poses = cell.poses(210)
        a = np.array([p.angles for p in poses])
        assert len(poses) == 210 and (a >= lo - 1e-9).all() and (a <= hi + 1e-9).all(), cell.name
        z = -np.array([p.palm_center[2] for p in poses])
        assert abs(np.median(z) - cell.distance_m) < 0.05, cell.name
        ry = np.degrees(np.abs([p.rotation[1] for p in poses])).max()
        assert ry > 0.8 * cell.turn_deg, cell.name
    assert {c.noise for c in MOTION_CELLS} == {"kinect", "tof", "sr305"}
    assert {c.hand for c in MOTION_CELLS} == {"right", "left"}
    # each gesture is held: the pointing hand's index straight, the others folded
    point = gesture_poses(["point"], frames=int(1.3 * 30), drift_deg=(0, 0, 0))[-1].angles
    assert abs(point[ANGLE_INDEX["index_mcp_flex"]]) < 1e-6
    assert np.degrees(point[ANGLE_INDEX["middle_mcp_flex"]]) > 80
    assert set(GESTURES) >= {"point", "v", "pinch", "fist", "thumb-up"}
    with pytest.raises(ValueError, match="unknown gesture 'wave'"):
        gesture_poses(["wave"])


def test_bench_motions_tracks_a_few_frames_of_each_cell_end_to_end(capsys):
    from tracker.bench_motions import CELLS as MOTION_CELLS, bench_motions, print_motions

    res = bench_motions(frames=2)
    assert [r["label"] for r in res["rows"]] == [c.name for c in MOTION_CELLS]
    assert all(r["frames"] == 2 and r["kind"] == "motion" for r in res["rows"])
    print_motions(res)
    out = capsys.readouterr().out
    assert "motions benchmark: 13 cells of 2 frames" in out and "turn +-150" in out
