"""Compiled inner loops of the refinement (numba).

The refinement linearizes its energy about ten times a frame, each time over a few hundred of
the hand's points and skin samples. In numpy each of those passes is some sixty calls on small
arrays, and the calls' overhead, not the arithmetic, is most of its time. Here each pass is one
loop over the points, compiled once (cached on disk beside this module), with the same
arithmetic as the numpy forms it replaces (:func:`tracker.fit.capsule_distance`,
:meth:`tracker.fit.DistanceGrid.lookup`, the silhouette and free-space terms of
:meth:`tracker.refine.PoseRefiner._blocks`); ``tests/test_kernels.py`` checks each against them.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _grid_lookup(x, y, z, origin, step, shape, table, offset):
    """Trilinear signed distance and outward gradient direction at a point of a grid's frame
    (DistanceGrid.lookup); inf and a zero normal outside the grid."""
    fx, fy, fz = (x - origin[0]) / step, (y - origin[1]) / step, (z - origin[2]) / step
    i, j, k = np.floor(fx), np.floor(fy), np.floor(fz)
    if not (0 <= i < shape[0] - 1 and 0 <= j < shape[1] - 1 and 0 <= k < shape[2] - 1):
        return np.inf, 0.0, 0.0, 0.0
    wx, wy, wz = fx - i, fy - j, fz - k
    base = offset + (int(i) * shape[1] + int(j)) * shape[2] + int(k)
    d = gx = gy = gz = 0.0
    for c in range(8):
        cx, cy, cz = (c >> 2) & 1, (c >> 1) & 1, c & 1
        w = (wx if cx else 1.0 - wx) * (wy if cy else 1.0 - wy) * (wz if cz else 1.0 - wz)
        row = base + (cx * shape[1] + cy) * shape[2] + cz
        d += w * table[row, 0]
        gx += w * table[row, 1]
        gy += w * table[row, 2]
        gz += w * table[row, 3]
    n = max(np.sqrt(gx * gx + gy * gy + gz * gz), 1e-12)
    return d, gx / n, gy / n, gz / n


@njit(cache=True, nogil=True)
def _capsule(px, py, pz, a, ab, l2, r0, dr, s):
    """Signed distance of a point to tapered capsule ``s`` (as in :func:`nearest_skin`) and
    the parameter t of its nearest axis point."""
    qx, qy, qz = px - a[s, 0], py - a[s, 1], pz - a[s, 2]
    t = min(max((qx * ab[s, 0] + qy * ab[s, 1] + qz * ab[s, 2]) / l2[s], 0.0), 1.0)
    ex, ey, ez = qx - t * ab[s, 0], qy - t * ab[s, 1], qz - t * ab[s, 2]
    return np.sqrt(ex * ex + ey * ey + ez * ez) - (r0[s] + t * dr[s]), t


@njit(cache=True, nogil=True, inline="always")
def _rigid(px, py, pz, rot, trans, scale, origin, step, shape, table, offset, r):
    """Signed distance (m) of a point to rigid piece ``r`` (as in :func:`nearest_skin`) and
    the outward direction there, in the piece's bone frame. The piece is its grid's scaled by
    ``scale[r]`` (3,) along the frame's axes: with D that scaling, the distance is the grid's d
    over |D^-1 n| and the normal D^-1 n, normalized (exact for a plane; for a uniform scale s,
    s d and n)."""
    qx, qy, qz = px - trans[r, 0], py - trans[r, 1], pz - trans[r, 2]
    sx, sy, sz = scale[r, 0], scale[r, 1], scale[r, 2]
    lx = (qx * rot[r, 0, 0] + qy * rot[r, 1, 0] + qz * rot[r, 2, 0]) / sx
    ly = (qx * rot[r, 0, 1] + qy * rot[r, 1, 1] + qz * rot[r, 2, 1]) / sy
    lz = (qx * rot[r, 0, 2] + qy * rot[r, 1, 2] + qz * rot[r, 2, 2]) / sz
    d, gx, gy, gz = _grid_lookup(lx, ly, lz, origin[r], step[r], shape[r], table, offset[r])
    if sx == sy and sy == sz:
        return d * sx, gx, gy, gz
    mx, my, mz = gx / sx, gy / sy, gz / sz
    m = max(np.sqrt(mx * mx + my * my + mz * mz), 1e-12)
    return d / m, mx / m, my / m, mz / m


@njit(cache=True, nogil=True)
def nearest_skin(points, a, ab, l2, r0, dr, rot, trans, scale, origin, step, shape, table,
                 offset, rigid_bones):
    """For each point (N, 3): its signed distance to the nearest piece of skin, the outward
    normal there (N, 3), and that piece's bone (N,).

    The pieces are the 15 tapered phalanx capsules (start ``a``, axis ``ab``, |ab|^2 = ``l2``,
    radius ``r0 + t dr``; bone 1 + s) and the rigid pieces r (bone ``rigid_bones[r]``), each a
    signed-distance grid (origin, step, shape, rows ``offset[r]`` on of ``table``, a scale-1
    hand's) in its bone's frame (rotation ``rot[r]``, origin ``trans[r]``), scaled along that
    frame's axes by ``scale[r]`` (R, 3): the hand's scale, and the palm's width across it. Nearest means the smallest |distance|; a rigid piece wins only when nearer
    than every capsule.
    """
    n_pts, n_caps, n_rigid = points.shape[0], a.shape[0], rot.shape[0]
    resid = np.empty(n_pts)
    nrm = np.empty((n_pts, 3))
    bone = np.empty(n_pts, np.int64)
    for n in range(n_pts):
        px, py, pz = points[n, 0], points[n, 1], points[n, 2]
        best, best_abs, bk, bt = 0.0, np.inf, 0, 0.0
        for s in range(n_caps):
            sd, t = _capsule(px, py, pz, a, ab, l2, r0, dr, s)
            if abs(sd) < best_abs:
                best, best_abs, bk, bt = sd, abs(sd), s, t
        ex = px - (a[bk, 0] + bt * ab[bk, 0])
        ey = py - (a[bk, 1] + bt * ab[bk, 1])
        ez = pz - (a[bk, 2] + bt * ab[bk, 2])
        ln = max(np.sqrt(ex * ex + ey * ey + ez * ez), 1e-9)
        resid[n], bone[n] = best, 1 + bk
        nrm[n, 0], nrm[n, 1], nrm[n, 2] = ex / ln, ey / ln, ez / ln
        r_abs, r_best = np.inf, -1
        r_d = r_nx = r_ny = r_nz = 0.0
        for r in range(n_rigid):
            d, gx, gy, gz = _rigid(px, py, pz, rot, trans, scale, origin, step, shape, table, offset, r)
            if abs(d) < r_abs:
                r_abs, r_best, r_d = abs(d), r, d
                r_nx = rot[r, 0, 0] * gx + rot[r, 0, 1] * gy + rot[r, 0, 2] * gz
                r_ny = rot[r, 1, 0] * gx + rot[r, 1, 1] * gy + rot[r, 1, 2] * gz
                r_nz = rot[r, 2, 0] * gx + rot[r, 2, 1] * gy + rot[r, 2, 2] * gz
        if r_best >= 0 and r_abs < best_abs:
            resid[n], bone[n] = r_d, rigid_bones[r_best]
            nrm[n, 0], nrm[n, 1], nrm[n, 2] = r_nx, r_ny, r_nz
    return resid, nrm, bone


@njit(cache=True, nogil=True)
def silhouette_rows(rot, trans, samples, sample_bones, fx, fy, cx, cy, width, height, mask,
                    depth_mm, box, labels, table, w_sil, w_free, margin_m):
    """The model-to-data rows of the refinement's energy (PoseRefiner._blocks) for skin
    samples (S, 3) on bones (S,), their bones posed by ``rot`` (B, 3, 3) and ``trans`` (B, 3).

    A sample whose pixel lies off the hand's ``mask`` gives two rows (u, then v; weight
    ``w_sil``) toward the nearest hand pixel (``table[labels[...]]`` in the window ``box``);
    one on the hand but in front of its reading by more than ``margin_m`` gives a free-space
    row (weight ``w_free``). Returns the rows' bones, points, directions and residuals (the
    u rows of every off sample first, then their v rows, then the free-space rows), the
    number off the hand and the number in front.
    """
    n_s = samples.shape[0]
    xs = np.empty((n_s, 3))
    us = np.empty(n_s)
    vs = np.empty(n_s)
    pix = np.empty((n_s, 2), np.int64)           # (u, v) of each sample's pixel, in the image
    seen = np.empty(n_s)                         # the reading there (m), for the free space
    status = np.zeros(n_s, np.int8)              # 0 on the hand, 1 off it, 2 in front of it
    n_off = n_front = 0
    u0, v0, u1, v1 = box[0], box[1], box[2], box[3]
    for i in range(n_s):
        b = sample_bones[i]
        sx, sy, sz = samples[i, 0], samples[i, 1], samples[i, 2]
        x = rot[b, 0, 0] * sx + rot[b, 0, 1] * sy + rot[b, 0, 2] * sz + trans[b, 0]
        y = rot[b, 1, 0] * sx + rot[b, 1, 1] * sy + rot[b, 1, 2] * sz + trans[b, 1]
        z = rot[b, 2, 0] * sx + rot[b, 2, 1] * sy + rot[b, 2, 2] * sz + trans[b, 2]
        d = -z
        u = cx + fx * x / d
        v = cy - fy * y / d
        xs[i, 0], xs[i, 1], xs[i, 2], us[i], vs[i] = x, y, z, u, v
        ui = min(max(int(np.rint(u)) if np.isfinite(u) else 0, 0), width - 1)
        vi = min(max(int(np.rint(v)) if np.isfinite(v) else 0, 0), height - 1)
        pix[i, 0], pix[i, 1] = ui, vi
        inside = u > -0.5 and u < width - 0.5 and v > -0.5 and v < height - 0.5
        if not (inside and mask[vi, ui]):
            status[i] = 1
            n_off += 1
        else:
            seen[i] = depth_mm[vi, ui] * 1e-3
            if seen[i] > 0 and seen[i] > d + margin_m:
                status[i] = 2
                n_front += 1
    n_rows = 2 * n_off + n_front
    rb = np.empty(n_rows, np.int64)
    rx = np.empty((n_rows, 3))
    ra = np.zeros((n_rows, 3))
    rr = np.empty(n_rows)
    j = jf = 0
    for i in range(n_s):
        b = sample_bones[i]
        d = -xs[i, 2]
        if status[i] == 1:
            ui, vi = pix[i, 0], pix[i, 1]
            lab = labels[min(max(vi, v0), v1 - 1) - v0, min(max(ui, u0), u1 - 1) - u0]
            tu, tv = table[lab, 0], table[lab, 1]
            # pixels -> metres at the sample's depth; d(u d / fx) = dx + (x / d) dz,
            # d(v d / fy) = -dy - (y / d) dz (d held fixed)
            rb[j] = rb[n_off + j] = b
            rx[j] = rx[n_off + j] = xs[i]
            ra[j, 0], ra[j, 2] = w_sil, w_sil * xs[i, 0] / d
            rr[j] = (us[i] - tu) * d / fx * w_sil
            ra[n_off + j, 1], ra[n_off + j, 2] = -w_sil, -w_sil * xs[i, 1] / d
            rr[n_off + j] = (vs[i] - tv) * d / fy * w_sil
            j += 1
        elif status[i] == 2:
            row = 2 * n_off + jf
            rb[row] = b
            rx[row, 0], rx[row, 1], rx[row, 2] = xs[i, 0], xs[i, 1], xs[i, 2]
            ra[row, 2] = w_free                                       # d(-d) = dz
            rr[row] = (seen[i] - margin_m - d) * w_free
            jf += 1
    return rb, rx, ra, rr, n_off, n_front


@njit(cache=True, nogil=True)
def jacobian_rows(W, V, bones, x, a):
    """Jacobian rows (N, P) of a . x for points ``x`` (N, 3) on ``bones`` (N,) and fixed
    directions ``a`` (N, 3), a point on bone b moving by W[b, j] x x + V[b, j] (B, P, 3)
    for parameter j: a . (w x x + v) = w . (x x a) + v . a (PoseRefiner._rows)."""
    n_rows, n_par = x.shape[0], W.shape[1]
    J = np.empty((n_rows, n_par))
    for n in range(n_rows):
        b = bones[n]
        ax, ay, az = a[n, 0], a[n, 1], a[n, 2]
        cx = x[n, 1] * az - x[n, 2] * ay                              # x x a
        cy = x[n, 2] * ax - x[n, 0] * az
        cz = x[n, 0] * ay - x[n, 1] * ax
        for j in range(n_par):
            J[n, j] = cx * W[b, j, 0] + cy * W[b, j, 1] + cz * W[b, j, 2] + \
                ax * V[b, j, 0] + ay * V[b, j, 1] + az * V[b, j, 2]
    return J


@njit(cache=True, nogil=True)
def add_joint_twists(W, V, bones, params, rows, axes, pivots, coef):
    """Add to the twists W, V (B, P, 3) (PoseRefiner.twists), for each entry i, joint row
    ``rows[i]``'s turn (axis, pivot, coupling factor) to bone ``bones[i]`` and parameter
    ``params[i]``: w = c axis, v = -c axis x pivot."""
    for i in range(bones.shape[0]):
        r, b, j = rows[i], bones[i], params[i]
        c = coef[r]
        ux, uy, uz = axes[r, 0], axes[r, 1], axes[r, 2]
        px, py, pz = pivots[r, 0], pivots[r, 1], pivots[r, 2]
        W[b, j, 0] += c * ux
        W[b, j, 1] += c * uy
        W[b, j, 2] += c * uz
        V[b, j, 0] -= c * (uy * pz - uz * py)
        V[b, j, 1] -= c * (uz * px - ux * pz)
        V[b, j, 2] -= c * (ux * py - uy * px)


@njit(cache=True, nogil=True)
def chain_transforms(base_R, base_p, lengths, flex, abd, bones, joints):
    """The five finger chains' bone transforms and joints (HandModel.local_transforms), into
    ``bones`` (rows 1 to 15: finger i's phalanx k at 1 + 3 i + k, (4, 4)) and ``joints``
    (rows 1 to 20: 1 + 4 i + k). Joint k turns by Rz(abd) Rx(flex) (``abd`` already
    negated), then its bone runs along its own +y for ``lengths[i, k]``."""
    for i in range(5):
        R = base_R[i].copy()
        p = base_p[i].copy()
        for k in range(3):
            c, s = np.cos(flex[i, k]), np.sin(flex[i, k])
            cz, sz = np.cos(abd[i, k]), np.sin(abd[i, k])
            Rj = np.array([[cz, -sz * c, sz * s], [sz, cz * c, -cz * s], [0.0, s, c]])
            joints[1 + 4 * i + k] = p
            R2 = np.empty((3, 3))
            for r in range(3):
                for q in range(3):
                    R2[r, q] = R[r, 0] * Rj[0, q] + R[r, 1] * Rj[1, q] + R[r, 2] * Rj[2, q]
            R = R2
            b = 1 + 3 * i + k
            bones[b, :3, :3] = R
            bones[b, :3, 3] = p
            p = p + R[:, 1] * lengths[i, k]
        joints[1 + 4 * i + 3] = p


@njit(cache=True, nogil=True)
def grid_distances(points, rot, trans, scale, origin, step, shape, table, offset):
    """Signed distance (R, N) of points (N, 3) to each rigid piece r (its grid, posed and
    scaled as in :func:`nearest_skin`; inf beyond it): SkinDistance.rigid_distance's
    distances."""
    n_pts, n_rigid = points.shape[0], rot.shape[0]
    out = np.empty((n_rigid, n_pts))
    for n in range(n_pts):
        for r in range(n_rigid):
            out[r, n] = _rigid(points[n, 0], points[n, 1], points[n, 2], rot, trans, scale, origin,
                               step, shape, table, offset, r)[0]
    return out


@njit(cache=True, nogil=True)
def capsule_group_distance(points, a, ab, l2, r0, dr, group):
    """Unsigned distance (N, S // group) of points (N, 3) to each group of ``group``
    consecutive tapered capsules (as in :func:`nearest_skin`; a candidate finger's phalanges):
    the nearest of the group's surfaces."""
    n_pts, n_groups = points.shape[0], a.shape[0] // group
    out = np.empty((n_pts, n_groups))
    for n in range(n_pts):
        px, py, pz = points[n, 0], points[n, 1], points[n, 2]
        for g in range(n_groups):
            best = np.inf
            for s in range(g * group, (g + 1) * group):
                best = min(best, abs(_capsule(px, py, pz, a, ab, l2, r0, dr, s)[0]))
            out[n, g] = best
    return out
