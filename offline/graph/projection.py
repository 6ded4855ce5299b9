"""Animation graphs: the projection of poses on the components' axes (paper 4.3, SPEC step 6).

A component's animation graph ``G_c(t)`` is the mean projection of its points' displacements on their axes,
``G = P x - b`` for a pose ``x`` flattened to (3N,). Offline projects whole takes (``animation_graphs``), the
stream and the model one pose at a time (``PoseProjection``), with the same ``P`` and ``b``.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

_CHUNK_VALUES = 1 << 22  # points per batch when projecting a take onto its axes


def animation_graphs(x_f: np.ndarray, x0: np.ndarray, axis: np.ndarray, label: np.ndarray, count: int) -> np.ndarray:
    """``G_c(t) = mean_{n in c} u_n . D_n(t)`` for every component (SPEC step 6).

    Parameters
    ----------
    x_f : (T, N, 3) float
        The filtered (stabilised) take.
    x0 : (N, 3) float
        Neutral pose.
    axis : (N, 3) float
        Signed axes ``u_n``.
    label : (N,) int
        Component of each point, -1 for none.
    count : int
        Number of components ``C``.

    Returns
    -------
    (T, C) float64
    """
    project, offset = graph_projection(x0, axis, label, count)
    frames, points, _ = x_f.shape
    out = np.empty((frames, count))
    step = max(1, _CHUNK_VALUES // (3 * points))
    for lo in range(0, frames, step):
        chunk = x_f[lo : lo + step].reshape(-1, 3 * points)
        out[lo : lo + step] = (project @ chunk.T).T - offset
    return out


def graph_projection(x0: np.ndarray, axis: np.ndarray, label: np.ndarray, count: int):
    """``G = P x - b`` for a pose ``x`` flattened to (3N,): ``P`` (C, 3N) sparse holds each member's axis
    divided by its component's size, ``b = P x0``. Offline projects whole takes with it (``PoseProjection``
    one pose at a time).

    Returns
    -------
    (scipy.sparse.csr_matrix (C, 3N), (C,) float64)
    """
    points = axis.shape[0]
    members = np.flatnonzero(label >= 0)
    sizes = np.bincount(label[members], minlength=count).astype(np.float64)
    rows = np.repeat(label[members], 3)
    cols = (3 * members[:, None] + np.arange(3)).reshape(-1)
    vals = (axis[members] / sizes[label[members]][:, None]).reshape(-1)
    project = sparse.csr_matrix((vals, (rows, cols)), shape=(count, 3 * points))
    return project, project @ np.asarray(x0, dtype=np.float64).reshape(-1)


class PoseProjection:
    """``G = P x - b`` for one pose at a time (the stream's every frame, a face's graph values).

    scipy's sparse product costs fixed Python work per call and leaves a new method-name string in CPython's
    type cache each time (memory that grows over thousands of calls): a pose is projected here with numpy
    only, by one dense product for small models, else by each point's weighted axis summed per component.
    """

    DENSE_ENTRIES = 1 << 15  # a dense (C, 3N) product up to this many entries is the faster one

    def __init__(self, x0: np.ndarray, axis: np.ndarray, label: np.ndarray, count: int):
        project, self.offset = graph_projection(x0, axis, label, count)
        self.count = count
        self.dense = project.toarray() if project.shape[0] * project.shape[1] <= self.DENSE_ENTRIES else None
        # P's entries laid out per point: each member's axis over its component's size, 0 elsewhere.
        weights = np.zeros(project.shape[1])
        weights[project.indices] = project.data
        self.weights = weights.reshape(-1, 3)
        self.bins = np.where(label >= 0, label, count)  # points in no component go to an extra bin, dropped
        self._scratch = np.empty(self.weights.shape)  # a whole pose's products, before `einsum_terms` sums them

    def __call__(self, x: np.ndarray, out: np.ndarray | None = None, offset: bool = True) -> np.ndarray:
        """``G`` (C,) of a pose ``x`` (N, 3); without ``offset``, ``P x`` (for a displacement from neutral)."""
        if self.dense is not None:
            out = np.dot(self.dense, x.reshape(-1), out=out)
            if offset:
                out -= self.offset
            return out
        return self.summed(self.products(x), out, offset)

    def products(self, x: np.ndarray, out: np.ndarray | None = None, rows: np.ndarray | None = None) -> np.ndarray:
        """Each point's weighted axis times its position (N,), the terms `summed` adds per component (a model
        without the dense product); with ``rows`` (K,), the terms of those points only (K,). A point's term reads
        only its own row, so the terms of a few rows are those rows' terms of the whole pose, to the bit.

        Each term is ``numpy.einsum("nk,nk->n", x, weights)``'s, bit for bit, by whole-array operations instead of
        einsum's loop of three products per point (several times faster): `einsum_terms`."""
        if rows is None:
            return einsum_terms(x, self.weights, out, self._scratch)
        return einsum_terms(np.take(x, rows, axis=0), np.take(self.weights, rows, axis=0), out)

    def products_at(self, x: np.ndarray, flat: np.ndarray) -> np.ndarray:
        """`products` of the points whose coordinates ``flat`` (3K,) indexes in a pose ``x`` (N, 3) (``3 n + j``,
        the three of each point in turn, as ``offline.blend.release.SupportRows.flat``): (K,), gathered by flat
        index (cheaper than by rows)."""
        xs = x.reshape(-1)[flat].reshape(-1, 3)
        return einsum_terms(xs, self.weights.reshape(-1)[flat].reshape(-1, 3))

    def summed(self, per_point: np.ndarray, out: np.ndarray | None = None, offset: bool = True) -> np.ndarray:
        """``G`` (C,) from the pose's `products` (N,), as ``__call__`` gives it."""
        sums = np.bincount(self.bins, weights=per_point, minlength=self.count + 1)[: self.count]
        if out is None:
            out = sums
        else:
            out[...] = sums
        if offset:
            out -= self.offset
        return out


def einsum_terms(
    x: np.ndarray, w: np.ndarray, out: np.ndarray | None = None, scratch: np.ndarray | None = None
) -> np.ndarray:
    """``numpy.einsum("nk,nk->n", x, w)`` of ``x`` and ``w`` (K, 3) into ``out`` (K,) (a new array when None):
    ``(x0 w0 + x2 w2) + x1 w1 + 0.0`` per point; ``scratch`` (K, 3), if given, holds the products (overwritten).

    That is the order numpy's kernel for it (``sum_of_products_contig_contig_outstride0_two``, built for numpy's
    baseline SIMD: on x86-64 two lanes of float64, each product rounded, then added, no fused multiply-add) sums a
    row of three in, each lane started from 0.0 and the result added to a zeroed output (the zeros change nothing
    but a negative zero into a positive one, which the last ``+ 0.0`` does here), so on such a build the two agree
    to the bit and the stream kept its results; elsewhere they agree within rounding (``tests/test_graph.py``).
    Einsum loops over the points in C, three products each; these are four whole-array operations. Operands not
    C-contiguous go to einsum itself.
    """
    if not (x.flags.c_contiguous and w.flags.c_contiguous):
        return np.einsum("nk,nk->n", x, w, out=out)
    p = np.multiply(x, w, out=scratch)
    out = np.add(p[:, 0], p[:, 2], out=out)
    out += p[:, 1]
    out += 0.0
    return out
