"""Compiled grid checks the constructive planner calls from Python (built with :mod:`._kernels`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from ._kernels import _blocked


@njit(cache=True)
def segments_free(mask, east0, north0, cell, a, b, u, out):
    """Segments ``a[m]``–``b[m]`` ``(n_seg, 2)`` sampled at the fractions ``u (n_s,)``: ``out[m]``
    1 when no sample is blocked on ``mask (ny, nx)`` (off the map is), else 0; each segment stops at
    its first blocked sample.  The samples are numpy's ``a + u * (b - a)``, bit for bit."""
    for m in range(a.shape[0]):
        dx = b[m, 0] - a[m, 0]
        dy = b[m, 1] - a[m, 1]
        ok = 1
        for i in range(u.shape[0]):
            if _blocked(a[m, 0] + u[i] * dx, a[m, 1] + u[i] * dy, mask, east0, north0, cell):
                ok = 0
                break
        out[m] = ok


@njit(cache=True)
def _heap_less(keys, seqs, i, j):
    return keys[i] < keys[j] or (keys[i] == keys[j] and seqs[i] < seqs[j])


@njit(cache=True)
def _heap_swap(keys, seqs, nodes, i, j):
    keys[i], keys[j] = keys[j], keys[i]
    seqs[i], seqs[j] = seqs[j], seqs[i]
    nodes[i], nodes[j] = nodes[j], nodes[i]


@njit(cache=True)
def _heap_pop(keys, seqs, nodes, size):
    """Move the last of ``size`` entries to the root and sift it down (the root was taken)."""
    size -= 1
    keys[0], seqs[0], nodes[0] = keys[size], seqs[size], nodes[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            return size
        if c + 1 < size and _heap_less(keys, seqs, c + 1, c):
            c += 1
        if not _heap_less(keys, seqs, c, i):
            return size
        _heap_swap(keys, seqs, nodes, i, c)
        i = c


@njit(cache=True)
def _heap_push(keys, seqs, nodes, size, key, seq, node):
    """Add an entry (the arrays grown when full): the arrays and the new size."""
    if size == keys.shape[0]:
        k2, s2, n2 = np.empty(2 * size), np.empty(2 * size, np.int64), np.empty(2 * size, np.int64)
        k2[:size], s2[:size], n2[:size] = keys, seqs, nodes
        keys, seqs, nodes = k2, s2, n2
    keys[size], seqs[size], nodes[size] = key, seq, node
    i = size
    while i > 0:
        p = (i - 1) // 2
        if not _heap_less(keys, seqs, i, p):
            break
        _heap_swap(keys, seqs, nodes, i, p)
        i = p
    return keys, seqs, nodes, size + 1


@njit(cache=True)
def grid_dijkstra(free, step_m, source, dist, pred):
    """Shortest routes from cell ``source`` (row * nx + col) over the 8-connected free cells of
    ``free (ny, nx)`` (a step joins two free cells; it is ``step_m`` long, a diagonal one
    ``step_m * sqrt 2``): ``dist (ny * nx,)`` metres (inf: unreachable) and ``pred (ny * nx,)`` the
    cell before each on its route (-9999: none).

    The same relaxation as scipy's ``csgraph.dijkstra`` on the grid's graph: a cell's distance is
    the least ``dist[u] + step`` over its neighbours, summed in that order, so the distances are
    the same numbers; its predecessor is the first neighbour taken from the queue that gives it.
    Cells of equal distance leave the queue in the order they entered it (scipy's Fibonacci heap
    mostly does the same: where two routes are exactly equally long it may choose the other)."""
    ny, nx = free.shape
    diag = step_m * 1.4142135623730951  # step_m * math.hypot(1, 1), as the graph's weights were
    dist[:] = np.inf
    pred[:] = -9999
    done = np.zeros(ny * nx, np.uint8)
    # A binary heap of (distance, push number, cell) entries; a cell's stale entries are skipped.
    keys, seqs, nodes = np.empty(64), np.empty(64, np.int64), np.empty(64, np.int64)
    keys[0], seqs[0], nodes[0] = 0.0, 0, source
    size, seq = 1, 0
    dist[source] = 0.0
    while size > 0:
        d, v = keys[0], nodes[0]
        size = _heap_pop(keys, seqs, nodes, size)
        if done[v] or d > dist[v]:
            continue
        done[v] = 1
        r = v // nx
        col = v - r * nx
        if not free[r, col]:
            continue
        for rr in range(max(r - 1, 0), min(r + 2, ny)):
            for cc in range(max(col - 1, 0), min(col + 2, nx)):
                u = rr * nx + cc
                if done[u] or not free[rr, cc]:
                    continue
                nd = d + (step_m if (rr == r or cc == col) else diag)
                if nd < dist[u]:
                    dist[u] = nd
                    pred[u] = v
                    seq += 1
                    keys, seqs, nodes, size = _heap_push(keys, seqs, nodes, size, nd, seq, u)
