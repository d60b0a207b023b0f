"""The pixel graph over a hand point cloud (paper sections 6 and 7), built without pixel loops.

Vertices are the hand pixels; an edge joins 8-neighbours whose 3D distance is under ``tau``.
Weights can be scaled per edge (the paper's beta: 1 inside a part, 10 across parts).
:class:`SearchGraph` holds such a graph as one symmetric CSR matrix whose weights are changed
in place between Dijkstra searches (the path reweighting of section 7).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

#: the 8 neighbour offsets (row, column); offset k and offset 7 - k are opposite, and the first
#: four hold each undirected 8-neighbour pair once
OFFSETS_8 = ((0, 1), (1, -1), (1, 0), (1, 1), (-1, -1), (-1, 0), (-1, 1), (0, -1))


class PixelGraph:
    """Edges between hand pixels ``pixels`` (N, 2; row, column) with their 3D lengths.

    ``neighbours[v, k]`` is the vertex at offset ``OFFSETS_8[k]`` from ``v`` when an edge
    joins them (-1 otherwise), of 3D length ``lengths8[v, k]`` (inf otherwise); ``i``, ``j``,
    ``length`` list each edge once (computed when first asked for).
    """

    def __init__(self, pixels: np.ndarray, points: np.ndarray, index: np.ndarray,
                 neighbours: np.ndarray, lengths8: np.ndarray):
        self.pixels = pixels        # (N, 2)
        self.points = points        # (N, 3)
        self.index = index          # (H, W) vertex id of each pixel, -1 elsewhere
        self.neighbours = neighbours
        self.lengths8 = lengths8
        self._edges = None

    def _edge_list(self):
        if self._edges is None:
            k, a = np.nonzero(self.neighbours[:, :4].T >= 0)   # offset-major
            self._edges = (a, self.neighbours[a, k], self.lengths8[a, k])
        return self._edges

    @property
    def i(self) -> np.ndarray:
        return self._edge_list()[0]

    @property
    def j(self) -> np.ndarray:
        return self._edge_list()[1]

    @property
    def length(self) -> np.ndarray:
        return self._edge_list()[2]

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
        if weights is not None:
            return dijkstra(self.matrix(weights), directed=False, indices=source, limit=limit,
                            return_predecessors=return_predecessors)
        # both directions straight from the neighbour table (no symmetrizing in the search)
        valid = self.neighbours >= 0
        indptr = np.zeros(len(self.pixels) + 1, np.int32)
        np.cumsum(valid.sum(1), out=indptr[1:])
        m = sp.csr_matrix((self.lengths8[valid], self.neighbours[valid], indptr),
                          shape=(len(self.pixels),) * 2)
        return dijkstra(m, directed=True, indices=source, limit=limit,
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
    n = len(pixels)
    index = np.full((H + 2) * Wp, -1, np.int32)          # one-pixel border of -1
    flat = (pixels[:, 0] + 1) * Wp + (pixels[:, 1] + 1)
    index[flat] = np.arange(n, dtype=np.int32)
    nb = index.take(flat[:, None] + _flat_offsets(Wp))   # (N, 8) pixel neighbour, -1 none
    none = nb < 0
    nb[none] = n                                         # vertex n: a point at the origin
    # lengths of the pairs at the first four offsets (each pair once), then the opposite
    # entries; + 1 micron: a zero-length edge would vanish from the sparse matrix
    x, y, z = (np.r_[c, 0.0] for c in np.asarray(points, np.float64).T)
    nb4 = nb[:, :4]
    dx, dy, dz = x.take(nb4) - x[:n, None], y.take(nb4) - y[:n, None], z.take(nb4) - z[:n, None]
    L = np.empty((n + 1, 8))
    L[n] = np.inf
    L[:n, :4] = np.sqrt(dx * dx + dy * dy + dz * dz) + 1e-6
    L[:n, 4:] = L.ravel().take(nb[:, 4:] * 8 + (3 - np.arange(4)))
    L = L[:n]
    keep = (L < tau) & ~none
    return PixelGraph(pixels=np.asarray(pixels), points=np.asarray(points, np.float64),
                      index=index.reshape(H + 2, Wp)[1:-1, 1:-1],
                      neighbours=np.where(keep, nb, -1).astype(np.int32),
                      lengths8=np.where(keep, L, np.inf))


def _flat_offsets(row_length: int) -> np.ndarray:
    return np.array([dv * row_length + du for dv, du in OFFSETS_8])


class SearchGraph:
    """A graph for repeated Dijkstra searches from one source while its weights change in place
    (the path reweighting of section 7).

    One CSR matrix over the N vertices plus a super-source S = N, from which every search
    starts: S has an edge to every vertex, of weight 0 to ``source`` and inf (no edge) to the
    others until :meth:`add_shortcut` gives one a weight (a shortcut from ``source``, whose
    distance from S is 0). The undirected edges of ``neighbours`` / ``weights`` (tables as in
    :class:`PixelGraph`) are stored in both directions, and so are those of :meth:`add_edges`.
    """

    def __init__(self, neighbours: np.ndarray, weights: np.ndarray, source: int):
        n, C = neighbours.shape
        self.n, self.source = n, source
        valid = neighbours >= 0
        cells = np.cumsum(valid.ravel(), dtype=np.int32) - 1   # CSR position of each cell
        self.counts = np.diff(np.r_[-1, cells[C - 1::C]])       # edges per vertex
        self._cols = neighbours[valid]
        self._data = weights[valid]
        # the reverse entry of the edge at (v, k) is at (neighbour, C - 1 - k)
        opposite = np.arange(C - 1, -1, -1, dtype=np.int32)
        self._reverse = cells.take((neighbours * np.int32(C) + opposite)[valid])
        # CSR positions of the edges leaving each vertex, -1 for none (a table as neighbours)
        self._pos = np.where(valid, cells.reshape(n, C), -1)
        self._build()

    def _build(self) -> None:
        n, m = self.n, len(self._cols)
        indptr = np.empty(n + 2, np.int32)
        indptr[0] = 0
        np.cumsum(self.counts, out=indptr[1:n + 1])
        indptr[n + 1] = m + n
        data = np.empty(m + n)
        data[:m] = self._data
        data[m:] = np.inf
        data[m + self.source] = 0.0
        cols = np.empty(m + n, np.int32)
        cols[:m] = self._cols
        cols[m:] = np.arange(n)
        self.matrix = sp.csr_matrix((data, cols, indptr), shape=(n + 1, n + 1))
        self.data = self.matrix.data            # the matrix's own arrays, changed in place
        self.indices = self.matrix.indices
        self.indptr = self.matrix.indptr
        self.from_s = self.data[m:]             # view: the weights of the edges S -> v

    def add_edges(self, a: np.ndarray, b: np.ndarray, w: np.ndarray):
        """Add the undirected edges (a, b) of weights w (before any reweighting); returns the
        CSR positions of the entries a -> b and b -> a."""
        m, e = len(self._cols), len(a)
        ra, rb = np.r_[a, b], np.r_[b, a]                       # both directions
        order = np.argsort(ra, kind="stable")
        ins = np.cumsum(self.counts)[ra[order]]                 # at the end of each row
        # new positions: of the old entries, and of the new ones (in ``order``)
        new_pos = np.arange(m) + np.cumsum(np.bincount(ins, minlength=m + 1))[:m]
        pos = np.empty(2 * e, np.int64)
        pos[order] = ins + np.arange(2 * e)
        size = m + 2 * e
        cols, data, rev = np.empty(size, np.int32), np.empty(size), np.empty(size, np.int64)
        cols[new_pos], cols[pos] = self._cols, rb
        data[new_pos], data[pos] = self._data, np.r_[w, w]
        rev[new_pos], rev[pos] = new_pos[self._reverse], np.r_[pos[e:], pos[:e]]
        self._cols, self._data, self._reverse = cols, data, rev
        self.counts = self.counts + np.bincount(ra, minlength=self.n)
        self._build()
        j = np.arange(int(self.counts.max()))
        self._pos = np.where(j < self.counts[:, None], self.indptr[:-2, None] + j, -1)
        return pos[:e], pos[e:]

    def add_shortcut(self, target: int, weight: float) -> None:
        """An edge of ``weight`` from the source to ``target``."""
        self.from_s[target] = min(self.from_s[target], weight)

    def scale_incident(self, factor: np.ndarray, vertices: np.ndarray) -> None:
        """Multiply the weight of every edge (p, q) touching ``vertices`` by
        min(factor[p], factor[q]) (``factor``, of length N, is 1 off ``vertices``); shortcuts
        are left as they are."""
        pos = self._pos[vertices]
        valid = pos >= 0
        idx = pos[valid]
        f = np.minimum(np.repeat(factor[vertices], np.count_nonzero(valid, 1)),   # (row-major)
                       factor[self.indices[idx]])
        # with the reverse entries: an edge between two of ``vertices`` is then listed twice,
        # with the same product both times (the assignment reads before it writes)
        both = np.concatenate((idx, self._reverse[idx]))
        self.data[both] = self.data[both] * np.concatenate((f, f))

    def search(self):
        """Dijkstra from the source: distances (N,) and predecessors (N,); the source and the
        vertices reached by a shortcut have predecessor N (see :meth:`path`)."""
        d, p = dijkstra(self.matrix, directed=True, indices=self.n, return_predecessors=True)
        return d[:-1], p[:-1]

    def search_from(self, vertices: np.ndarray, dist: np.ndarray, cut: np.ndarray):
        """Dijkstra from ``vertices`` at distances ``dist`` instead of from the source, the
        entries at CSR positions ``cut`` left out."""
        saved, self.data[cut] = self.data[cut].copy(), np.inf
        from_s = self.from_s.copy()
        self.from_s[:] = np.inf
        self.from_s[vertices] = dist
        try:
            return self.search()
        finally:
            self.from_s[:] = from_s
            self.data[cut] = saved

    def path(self, pred: np.ndarray, target: int) -> np.ndarray:
        """Vertices of the shortest path from the source to ``target`` (``pred`` of
        :meth:`search`)."""
        pred = memoryview(pred)                 # Python ints, fast one at a time
        n = self.n
        path = [target]
        p = pred[target]
        while 0 <= p < n:
            path.append(p)
            p = pred[p]
        if path[-1] != self.source:                              # reached by a shortcut
            path.append(self.source)
        return np.array(path[::-1])
