"""The palm's plane and the global rotation it gives (paper section 8.1), and the forearm's
image axis.

The palm normal v_n is the smallest-eigenvalue eigenvector of the palm points; with the image
vector v_t^- from the palm centre toward the fingers it gives (rx, ry, rz) in closed form (eqs.
(1), (8)). Beyond the paper: the palm plane as a RANSAC plane with nothing behind it, and the
forearm's principal image axis (tracker.pose uses both).
"""

from __future__ import annotations

import numpy as np


def palm_normal(points: np.ndarray) -> np.ndarray:
    """v_n: the smallest-eigenvalue eigenvector of the palm points' covariance, facing the camera."""
    c = points - points.mean(0)
    w, V = np.linalg.eigh(c.T @ c / max(len(points) - 1, 1))
    n = V[:, 0]
    # the palm faces the camera within eq. (1): the normal points toward it (+z, to the viewer)
    return n if n @ (-points.mean(0)) > 0 else -n


def palm_plane_inliers(points: np.ndarray, tol_m: float, hypotheses: int = 64,
                       behind_weight: float = 3.0, score_points: int = 400, seed: int = 0) -> np.ndarray:
    """Mask of the points on the palm plane: a RANSAC plane that nothing lies behind (beyond the paper).

    Points labelled palm that are not palm are curled fingers (or the thumb) lying over it,
    in front of the palm as the camera sees it; so of the planes through three of the points,
    the one kept has the most points within ``tol_m`` of it, less ``behind_weight`` times the
    points more than 2 ``tol_m`` behind it (a plane through the fingers has the palm behind it),
    counted on about ``score_points`` of the points; the least-squares plane of its inliers
    then gives the final inliers.
    """
    n_pts = len(points)
    rng = np.random.default_rng(seed)
    tri = points[rng.integers(0, n_pts, (hypotheses, 3))]              # (H, 3, 3)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1)
    ok = ln > 1e-9
    if not ok.any():
        return np.ones(n_pts, bool)
    nrm = nrm[ok] / ln[ok, None]
    o = tri[ok, 0]
    nrm *= np.where((nrm * -o).sum(1) < 0, -1.0, 1.0)[:, None]      # toward the camera
    sub = points[::max(1, n_pts // score_points)]                      # scored on a subset
    h = sub @ nrm.T - (o * nrm).sum(1)                                 # (n, H), > 0 in front
    score = (np.abs(h) < tol_m).sum(0) - behind_weight * (h < -2 * tol_m).sum(0)
    best = int(np.argmax(score))
    keep = np.abs((points - o[best]) @ nrm[best]) < tol_m
    if keep.sum() < 3:
        return np.ones(n_pts, bool)
    # refit: the least-squares plane of the inliers, and its inliers
    q = points[keep]
    c = q - q.mean(0)
    n = np.linalg.eigh(c.T @ c)[1][:, 0]
    return np.abs((points - q.mean(0)) @ n) < tol_m


def rotation_from_vectors(normal: np.ndarray, direction_uv: np.ndarray,
                          limits_deg: np.ndarray) -> np.ndarray:
    """(rx, ry, rz) from the palm normal v_n and the image vector v_t^- (du, dv), eqs. (1), (8).

    rz = arctan(-x_t / y_t) with (x_t, y_t) = (du, -dv) (image v runs down); then with
    w = Rz(-rz) v_n = (sin ry cos rx, -sin rx, cos ry cos rx), rx = -asin(w_y) and
    ry = atan2(w_x, w_z), each clipped to the ranges of eq. (1).
    """
    lim = np.radians(limits_deg)
    x_t, y_t = float(direction_uv[0]), -float(direction_uv[1])
    rz = np.arctan2(-x_t, y_t)                                          # eq. (8), theta_z
    c, s = np.cos(rz), np.sin(rz)
    w = np.array([c * normal[0] + s * normal[1], -s * normal[0] + c * normal[1], normal[2]])
    rx = -np.arcsin(np.clip(w[1], -1.0, 1.0))
    ry = np.arctan2(w[0], w[2])
    return np.clip(np.array([rx, ry, rz]), lim[:, 0], lim[:, 1])


def forearm_axis(det, band: tuple[float, float] = (1.4, 4.0)) -> np.ndarray:
    """Unit image direction (du, dv) of the forearm, from the palm toward the elbow.

    The principal axis of the forearm pixels (the detected object beyond the hand region, in
    a band of palm radii around the palm), so that an off-centre palm circle does not tilt
    it; the detector's palm-to-forearm direction when too few forearm pixels are seen.
    """
    d0 = np.asarray(det.forearm_dir, float)
    if det.object_mask is None or det.mask is None:
        return d0
    v, u = np.nonzero(det.object_mask & ~det.mask)
    off = np.stack([u - det.palm_px[0], v - det.palm_px[1]], 1)
    r = np.linalg.norm(off, axis=1)
    sel = (r > band[0] * det.palm_radius_px) & (r < band[1] * det.palm_radius_px) & (off @ d0 > 0)
    if sel.sum() < 30:
        return d0
    x = off[sel] - off[sel].mean(0)
    w, V = np.linalg.eigh(x.T @ x)
    if w[1] < 2.0 * w[0]:                     # not elongated: no clear axis
        return d0
    a = V[:, 1]
    return a if a @ d0 > 0 else -a
