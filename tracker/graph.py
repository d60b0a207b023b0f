"""The pixel graph over a hand point cloud (paper sections 6 and 7), built without pixel loops.

Vertices are the hand pixels; an edge joins 8-neighbours whose 3D distance is under ``tau``.
Weights can be scaled per edge (the paper's beta: 1 inside a part, 10 across parts).
:class:`SearchGraph` holds such a graph as one symmetric CSR matrix whose weights are changed
in place between Dijkstra searches (the path reweighting of section 7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

#: the 8 neighbour offsets (row, column); offset k and offset 7 - k are opposite, and the first
#: four hold each undirected 8-neighbour pair once
OFFSETS_8 = ((0, 1), (1, -1), (1, 0), (1, 1), (-1, -1), (-1, 0), (-1, 1), (0, -1))


@dataclass
class PixelGraph:
    """Edges (i, j, d) between hand pixels ``pixels`` (row, column), with 3D lengths ``d``.

    The same edges as a table: ``neighbours[v, k]`` is the vertex at offset ``OFFSETS_8[k]``
    from ``v`` when an edge joins them (-1 otherwise), of 3D length ``lengths8[v, k]``.
    """

    pixels: np.ndarray      # (N, 2)
    points: np.ndarray      # (N, 3)
    index: np.ndarray       # (H, W) vertex id of each pixel, -1 elsewhere
    i: np.ndarray
    j: np.ndarray
    length: np.ndarray
    neighbours: np.ndarray  # (N, 8) int32
    lengths8: np.ndarray    # (N, 8), inf where there is no edge

    def matrix(self, weights: np.ndarray | None = None) -> sp.csr_matrix:
        """Sparse adjacency with ``length * weights``, each edge once (use undirected search)."""
        w = self.length if weights is None else self.length * weights
        n = len(self.pixels)
        return sp.csr_matrix((w, (self.i, self.j)), shape=(n, n))

    def nearest_vertex(self, uv) -> int:
        """The vertex nearest to pixel ``(u, v)``."""
        d = np.hypot(self.pixels[:, 1] - uv[0], self.pixels[:, 0] - uv[1])
        return int(np.argmin(d))

    def geodesic(self, source: int, limit: float = np.inf, weights: np.ndarray | None = None,
                 return_predecessors: bool = False):
        """Dijkstra distances (m) from vertex ``source`` to every vertex (inf beyond ``limit``)."""
        return dijkstra(self.matrix(weights), directed=False, indices=source, limit=limit,
                        return_predecessors=return_predecessors)


def pixel_graph(mask: np.ndarray, points_image: np.ndarray, tau: float) -> PixelGraph:
    """Graph over the pixels of ``mask`` with 3D positions ``points_image`` (H, W, 3).

    An edge joins 8-neighbours both in the mask whose 3D distance is under ``tau`` (m).
    Work is over the hand's pixels only (a neighbour lookup per offset), not the whole frame.
    """
    v, u = np.nonzero(mask)
    return point_graph(np.stack([v, u], 1), points_image[v, u], mask.shape, tau)


def point_graph(pixels: np.ndarray, points: np.ndarray, shape, tau: float) -> PixelGraph:
    """The graph of :func:`pixel_graph` over the distinct pixels ``pixels`` (N, 2; row,
    column, in row-major order) of an image of ``shape``, with 3D positions ``points`` (N, 3)."""
    H, W = shape
    Wp = W + 2
    index = np.full((H + 2) * Wp, -1, np.int32)          # one-pixel border of -1
    flat = (pixels[:, 0] + 1) * Wp + (pixels[:, 1] + 1)
    n = len(pixels)
    index[flat] = np.arange(n, dtype=np.int32)
    offsets = np.array([dv * Wp + du for dv, du in OFFSETS_8])
    nb = index[flat[:, None] + offsets[None, :]]          # (N, 8) pixel neighbour, -1 none
    half = nb[:, :4]
    a, k = np.nonzero(half >= 0)                          # each pair once, vertex-major
    b = half[a, k]
    pts = np.asarray(points, np.float64)
    x, y, z = pts.T
    dx, dy, dz = x.take(a) - x.take(b), y.take(a) - y.take(b), z.take(a) - z.take(b)
    # + 1 micron: a zero-length edge would vanish from the sparse matrix
    dist = np.sqrt(dx * dx + dy * dy + dz * dz) + 1e-6
    L = np.full((n + 1, 8), np.inf)                       # row n: the absent neighbour -1
    L[a, k] = dist
    L[:n, 4:] = L[nb[:, 4:], 3 - np.arange(4)]            # the opposite entry of each pair
    L = L[:n]
    keep = L < tau
    neighbours = np.where(keep, nb, -1).astype(np.int32)
    # the edge list, offset-major as parse.py and the tests have it
    kk, aa = np.nonzero(keep[:, :4].T)
    return PixelGraph(pixels=np.asarray(pixels), points=pts,
                      index=index.reshape(H + 2, Wp)[1:-1, 1:-1],
                      i=aa, j=neighbours[aa, kk], length=L[aa, kk],
                      neighbours=neighbours, lengths8=np.where(keep, L, np.inf))


class SearchGraph:
    """A graph for repeated Dijkstra searches from one source while its weights change in place
    (the path reweighting of section 7).

    One CSR matrix over the N vertices plus a super-source S = N, from which every search
    starts: S has a zero-weight edge to ``source`` and ``slots`` spare edges, each set later to
    a target and a weight with :meth:`set_slot` (a shortcut from ``source``: the distance of
    ``source`` from S is 0). The undirected edges of ``neighbours`` / ``weights`` (tables as
    in :class:`PixelGraph`) are stored in both directions, and so are the ``extra`` edges
    (a, b, w).
    """

    def __init__(self, neighbours: np.ndarray, weights: np.ndarray, source: int, slots: int,
                 extra: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
        n, C = neighbours.shape
        self.n, self.source = n, source
        valid = neighbours >= 0
        cells = np.cumsum(valid.ravel(), dtype=np.int32) - 1   # CSR position of each cell
        counts = valid.sum(1)
        m = int(counts.sum())
        cols, data = neighbours[valid], weights[valid]
        # the reverse entry of the edge at (v, k) is at (neighbour, 7 - k)
        vv, kk = np.nonzero(valid)
        reverse = cells[cols * C + (C - 1 - kk)]
        if extra is not None and len(extra[0]):
            a, b, w = (np.asarray(x) for x in extra)
            e = len(a)
            ra, rb = np.r_[a, b], np.r_[b, a]                   # both directions
            order = np.argsort(ra, kind="stable")
            ins = np.cumsum(counts)[ra[order]]                  # at the end of each row
            cols = np.insert(cols, ins, rb[order])
            data = np.insert(data, ins, np.r_[w, w][order])
            shift = np.cumsum(np.bincount(ins, minlength=m + 1))
            new_pos = np.arange(m) + shift[:m]                   # new position of old entries
            pos = np.empty(2 * e, np.int64)                      # new position of extra entries
            pos[order] = ins + np.arange(2 * e)
            reverse = np.insert(new_pos[reverse], ins, pos[(order + e) % (2 * e)])
            counts = counts + np.bincount(ra, minlength=n)
            m += 2 * e
        k = slots + 1
        indptr = np.zeros(n + 2, np.int32)
        np.cumsum(counts, out=indptr[1:n + 1])
        indptr[n + 1] = m + k
        self.matrix = sp.csr_matrix(
            (np.concatenate([data, [0.0], np.full(slots, np.inf)]),
             np.concatenate([cols, np.full(k, source)]).astype(np.int32), indptr),
            shape=(n + 1, n + 1))
        self.data = self.matrix.data            # the matrix's own arrays, changed in place
        self.indices = self.matrix.indices
        self.indptr = self.matrix.indptr
        self.rows = np.repeat(np.arange(n, dtype=np.int32), counts)
        self.reverse = reverse
        self.slot_pos = m + 1 + np.arange(slots)
        self.used_slots = 0

    @classmethod
    def from_graph(cls, g: PixelGraph, weights8: np.ndarray, source: int, slots: int,
                   extra=None) -> "SearchGraph":
        return cls(g.neighbours, weights8, source, slots, extra)

    def set_slot(self, target: int, weight: float) -> None:
        """Point the next spare edge from the source at ``target`` with ``weight``."""
        p = self.slot_pos[self.used_slots]
        self.indices[p] = target
        self.data[p] = weight
        self.used_slots += 1

    def scale_incident(self, factor: np.ndarray, vertices: np.ndarray) -> None:
        """Multiply the weight of every edge (p, q) touching ``vertices`` by
        min(factor[p], factor[q]) (``factor``, of length N, is 1 off ``vertices``); the source's
        spare edges are left as they are."""
        start, stop = self.indptr[vertices], self.indptr[vertices + 1]
        counts = stop - start
        idx = np.repeat(start - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        inside = np.zeros(self.n, bool)
        inside[vertices] = True
        out = self.reverse[idx[~inside[self.indices[idx]]]]  # reverse entries in other rows
        idx = np.concatenate([idx, out])
        self.data[idx] *= np.minimum(factor[self.rows[idx]], factor[self.indices[idx]])

    def search(self):
        """Dijkstra from the source: distances (N,) and predecessors (N,), where the source
        and the targets reached by a spare edge have predecessor N (the super-source)."""
        d, p = dijkstra(self.matrix, directed=True, indices=self.n, return_predecessors=True)
        return d[:-1], p[:-1]
