"""The pixel graph over a hand point cloud (paper sections 6 and 7), built without pixel loops.

Vertices are the hand pixels; an edge joins 8-neighbours whose 3D distance is under ``tau``.
Weights can be scaled per edge (the paper's beta: 1 inside a part, 10 across parts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

_HALF_8 = ((0, 1), (1, -1), (1, 0), (1, 1))  # each undirected 8-neighbour pair once


@dataclass
class PixelGraph:
    """Edges (i, j, d) between hand pixels ``pixels`` (row, column), with 3D lengths ``d``."""

    pixels: np.ndarray      # (N, 2)
    points: np.ndarray      # (N, 3)
    index: np.ndarray       # (H, W) vertex id of each pixel, -1 elsewhere
    i: np.ndarray
    j: np.ndarray
    length: np.ndarray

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
    H, W = mask.shape
    index = np.full((H + 2, W + 2), -1, np.int64)        # one-pixel border of -1
    v, u = np.nonzero(mask)
    n = v.size
    index[v + 1, u + 1] = np.arange(n)
    pts = points_image[v, u]
    I, J, L = [], [], []
    for dv, du in _HALF_8:
        nb = index[v + 1 + dv, u + 1 + du]
        ok = nb >= 0
        ia, ib = np.flatnonzero(ok), nb[ok]
        # + 1 micron: a zero-length edge would vanish from the sparse matrix
        dist = np.linalg.norm(pts[ia] - pts[ib], axis=1) + 1e-6
        keep = dist < tau
        I.append(ia[keep])
        J.append(ib[keep])
        L.append(dist[keep])
    return PixelGraph(pixels=np.stack([v, u], 1), points=pts, index=index[1:-1, 1:-1],
                      i=np.concatenate(I), j=np.concatenate(J), length=np.concatenate(L))
