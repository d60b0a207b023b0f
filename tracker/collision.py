"""Fingers that pass through each other (beyond the paper).

The depth alone lets two model fingers share one real finger's points: each explains them
about as well, and the data term cannot tell which of the two should move over to the empty
neighbour. Real fingers cannot overlap, so trackers of real hands add a collision term
(htrack, Tagliasacchi et al. 2015, sec. 4; sphere-meshes, Tkach et al. 2016). Here the
fingers' phalanges are the capsules of :class:`tracker.fit.SkinDistance` (a segment with a
radius tapering linearly along it), and a pair of phalanges of two fingers collides where the
distance between their axes is below the sum of their radii there, less a slack: the skin is
soft and the capsules are a little fatter than the mesh, so fingers pressed together touch
without counting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: every pair of the 15 phalanges (finger f, phalanx k -> 3 f + k) that lie on two fingers
_I, _J = np.triu_indices(15, k=1)
_PAIRS = _I // 3 != _J // 3
PAIR_I, PAIR_J = _I[_PAIRS], _J[_PAIRS]


@dataclass
class Contacts:
    """The colliding phalanx pairs of a pose (each array has one entry per contact)."""

    i: np.ndarray          # (C,) phalanx index of the first capsule (0..14)
    j: np.ndarray          # (C,) of the second
    x_i: np.ndarray        # (C, 3) the nearest points on the two axes
    x_j: np.ndarray
    normal: np.ndarray     # (C, 3) unit, from x_j toward x_i
    depth: np.ndarray      # (C,) how deep they overlap, beyond the slack (m, > 0)


def closest_on_segments(a: np.ndarray, u: np.ndarray, b: np.ndarray, v: np.ndarray):
    """Parameters (s, t) in [0, 1] of the closest points a + s u and b + t v of pairs of
    segments (arrays (N, 3); the clamped solution of the 2 x 2 normal equations, then each
    parameter clamped again given the other, which is exact for segments)."""
    w = a - b
    uu = np.einsum("nk,nk->n", u, u)
    vv = np.einsum("nk,nk->n", v, v)
    uv = np.einsum("nk,nk->n", u, v)
    uw = np.einsum("nk,nk->n", u, w)
    vw = np.einsum("nk,nk->n", v, w)
    den = uu * vv - uv ** 2
    par = den < 1e-12 * uu * vv + 1e-20
    s = np.where(par, 0.0, (uv * vw - vv * uw) / np.where(par, 1.0, den))
    s = np.clip(s, 0.0, 1.0)
    t = np.clip((uv * s + vw) / np.maximum(vv, 1e-20), 0.0, 1.0)
    s = np.clip((uv * t - uw) / np.maximum(uu, 1e-20), 0.0, 1.0)
    return s, t


def finger_contacts(a: np.ndarray, ab: np.ndarray, r0: np.ndarray, r1: np.ndarray,
                    slack: float = 0.3) -> Contacts:
    """The pairs of phalanx capsules of two different fingers that overlap.

    Parameters
    ----------
    a, ab : (15, 3) arrays
        Each phalanx axis' start and vector (SkinDistance.segments).
    r0, r1 : (15,) arrays
        The capsules' radii at the axis' start and end.
    slack : float
        Overlap allowed, as a share of the two radii's sum.

    Returns
    -------
    Contacts
    """
    i, j = PAIR_I, PAIR_J
    s, t = closest_on_segments(a[i], ab[i], a[j], ab[j])
    xi = a[i] + s[:, None] * ab[i]
    xj = a[j] + t[:, None] * ab[j]
    gap = xi - xj
    dist = np.linalg.norm(gap, axis=1)
    reach = (r0[i] + s * (r1[i] - r0[i])) + (r0[j] + t * (r1[j] - r0[j]))
    depth = (1.0 - slack) * reach - dist
    hit = depth > 0
    n = gap[hit] / np.maximum(dist[hit, None], 1e-9)
    return Contacts(i[hit], j[hit], xi[hit], xj[hit], n, depth[hit])
