"""Readings that belong to no surface, dropped before detection (tracker.clean)."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.clean import between_surfaces, drop_flying_pixels, neighbour_support, reduce_depth
from tracker.config import CleanConfig
from tracker.model import HandModel
from tracker.noise import ToFNoise
from tracker.render import Renderer
from tracker.synth import BACKGROUND_MM, sequence_poses

from .fakes import plate_with_mixed_ring

FX = 285.0


def test_mixed_readings_at_a_plate_edge_go_and_both_surfaces_stay():
    rng = np.random.default_rng(0)
    d = np.full((120, 160), 1200.0, np.float32)            # a wall at 1.2 m
    d[40:80, 50:110] = 600.0                                 # a plate at 0.6 m in front of it
    d[20:25, 10:15] = 0.0                                    # a hole in the wall
    ring = np.zeros(d.shape, bool)                           # the plate's outermost pixels
    ring[39:81, 49:111] = True
    ring[40:80, 50:110] = False
    d[ring] = rng.uniform(650.0, 1150.0, ring.sum())         # mix the two: flying readings
    out = drop_flying_pixels(d, FX)
    assert np.mean(out[ring] == 0) > 0.9
    keep = ~ring & (d > 0)
    assert np.array_equal(out[keep], d[keep])                # plate, wall, hole as they were
    assert (out[20:25, 10:15] == 0).all()


def test_a_steep_surface_keeps_its_readings_and_scattered_ones_go():
    # a surface turned 70 deg from the ray, in any direction of the image: its depth steps by
    # 2.7 footprints a pixel, under the tolerance's slope of 3 footprints
    v, u = np.mgrid[0:100, 0:100].astype(np.float32)
    for a in np.radians([0.0, 30.0, 45.0, 80.0]):
        x = np.cos(a) * (u - 50.0) + np.sin(a) * (v - 50.0)
        d = 700.0 * (1.0 + np.tan(np.radians(70.0)) * x / FX)
        assert np.array_equal(drop_flying_pixels(d, FX, CleanConfig(min_support=3)), d)
    # readings on no surface (each anywhere within 40 cm): a neighbour agrees by chance with
    # p ~ 2 x 10 / 400, so with one needed 0.95^8 = 66 % of them go, with two 94 %
    d = np.random.default_rng(2).uniform(500.0, 900.0, (100, 100)).astype(np.float32)
    assert np.mean(drop_flying_pixels(d, FX, CleanConfig(min_support=1)) == 0) > 0.6
    assert np.mean(drop_flying_pixels(d, FX, CleanConfig(min_support=2)) == 0) > 0.9


def test_mixed_readings_that_agree_with_each_other_go_too():
    # a plate's edge whose mixed readings lie at nearly one depth (the edge crosses each
    # footprint at about the same place): each has neighbours on its own "surface", so the
    # support test keeps them; each also has the plate nearer and the wall farther, which no
    # reading on either surface has
    d, ring = plate_with_mixed_ring((80, 100), (20, 60, 30, 70), seed=4)
    assert np.all(drop_flying_pixels(d, FX, CleanConfig(between_share=1.0))[ring] > 0)
    out = drop_flying_pixels(d, FX)
    assert np.all(out[ring] == 0)
    assert np.array_equal(out[~ring], d[~ring])              # plate and wall as they were
    b = between_surfaces(d, 10.0)
    assert np.array_equal(b, ring)
    # a camera that does not mix: the two readings between two surfaces (a steep one's, 2 of
    # the some 300 beside a step) stay
    one = np.full((80, 100), 1000.0, np.float32)
    one[20:60, 30:70] = 600.0
    one[19, 40:42] = 800.0
    assert between_surfaces(one, 10.0)[19, 40:42].all()
    assert not between_surfaces(one, 10.0, 0.15).any()
    assert np.all(drop_flying_pixels(one, FX)[19, 40:42] == 800.0)
    # binned, the mixed readings are judged at the input's resolution
    red = reduce_depth(d, 2, FX)
    assert not np.any((red > 610.0) & (red < 990.0))


def test_support_counts_the_agreeing_neighbours():
    d = np.array([[500, 500, 0], [500, 505, 600], [530, 500, 500]], np.float32)
    s = neighbour_support(d, 6.0)
    assert s[1, 1] == 5            # all but the hole, the 600 and the 530
    assert s[1, 2] == 0 and s[0, 0] == 3


def test_min_support_zero_keeps_everything():
    d = np.random.default_rng(1).uniform(300, 2000, (30, 40)).astype(np.float32)
    assert drop_flying_pixels(d, FX, CleanConfig(min_support=0)) is d


def test_tof_flying_pixels_around_a_hand_mostly_go():
    # the ToF noise model's mixed readings beside the fingers go; the hand's own stay
    sensor = ToFNoise()
    K = sensor.camera
    with Renderer(K, HandModel(), background_mm=BACKGROUND_MM) as r:
        clean = r.render(sequence_poses("abduction")[10], with_points=False).depth_mm
    noisy = sensor.apply(clean, np.random.default_rng(0))
    out = drop_flying_pixels(noisy, K.fx)
    hand = (clean > 0) & (clean < BACKGROUND_MM - 100)
    read = noisy > 0
    off = read & (np.abs(noisy - clean) > 15.0)              # far from the clean surface
    on = read & hand & (np.abs(noisy - clean) <= 5.0)        # on it (3 sigma of the range noise)
    assert off.sum() > 200
    # measured: 99 % of the flying readings dropped (83 % by the support test alone), 99.8 %
    # of the hand's kept (the rest are edge readings mixed by less than 5 mm)
    assert np.mean(out[off] == 0) > 0.95
    assert np.mean(out[on] > 0) > 0.99


def test_binning_halves_the_noise_of_a_surface_and_keeps_its_edges():
    rng = np.random.default_rng(3)
    d = np.full((200, 240), 1200.0, np.float32)              # a wall at 1.2 m
    d[50:150, 61:181] = 600.0                                # a plate, its left edge mid-block
    d[10:14, 10:14] = 0.0                                    # a hole
    sigma = 1.5
    noisy = d + rng.standard_normal(d.shape).astype(np.float32) * sigma * (d > 0)
    out = reduce_depth(noisy, 2, FX, CleanConfig(min_support=0))
    assert out.shape == (100, 120) and out.dtype == np.float32
    inner = out[30:70, 35:85] - 600.0                        # inside the plate
    assert abs(inner.std() / (sigma / 2) - 1.0) < 0.1        # 4 readings a block: sigma / 2
    assert abs(inner.mean()) < 0.05
    # a block across the plate's edge takes its first pixel's surface only (no 900 mm mix),
    # and the silhouette is where subsampling puts it
    assert np.array_equal(np.abs(out - 600.0) < 10.0, np.abs(noisy[::2, ::2] - 600.0) < 10.0)
    assert np.all((np.abs(out - 600.0) < 10.0) | (np.abs(out - 1200.0) < 10.0) | (out == 0))
    assert (out[5:7, 5:7] == 0).all()                        # the hole's blocks stay holes
    assert np.array_equal(reduce_depth(noisy, 1, FX), noisy)


def test_reducing_a_frame_drops_mixed_readings_before_binning():
    d = np.full((40, 40), 800.0, np.float32)
    d[10:30, 10:30] = 500.0
    # a flying column (mixed readings, each at its own depth between the two surfaces), the
    # first pixels of their blocks: binned as they are, they stay
    d[10:30, 8] = np.resize([560.0, 640.0, 720.0], 20)
    kept = reduce_depth(d, 2, FX, CleanConfig(min_support=0, between_share=1.0))[5:15, 4]
    assert np.all((kept > 550.0) & (kept < 730.0))
    out = reduce_depth(d, 2, FX)
    assert out.shape == (20, 20)
    assert not np.any((out > 510.0) & (out < 790.0))         # dropped first: no block keeps them
    assert np.array_equal(reduce_depth(d, 2, FX, CleanConfig(bin=False)), d[::2, ::2])
    # an odd size: both modes give (H // 2, W // 2), the last partial block left out
    odd = d[:39, :37]
    assert reduce_depth(odd, 2, FX).shape == reduce_depth(odd, 2, FX, CleanConfig(bin=False)).shape == (19, 18)
