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
def grid_dijkstra(free, step_m, source, dist, pred):
    """Shortest routes from cell ``source`` (row * nx + col) over the 8-connected free cells of
    ``free (ny, nx)`` (a step joins two free cells; it is ``step_m`` long, a diagonal one
    ``step_m * sqrt 2``): ``dist (ny * nx,)`` metres (inf: unreachable) and ``pred (ny * nx,)`` the
    cell before each on its route (-9999: none).

    The same relaxation as scipy's ``csgraph.dijkstra`` on :func:`.seeding._grid_graph`'s graph:
    a cell's distance is the least ``dist[u] + step`` over its neighbours, summed in that order,
    so the distances are the same numbers; its predecessor is the first neighbour taken from the
    queue that gives it.  Cells of equal distance leave the queue in the order they entered it
    (scipy's Fibonacci heap mostly does the same: where two routes are exactly equally long it may
    choose the other one)."""
    ny, nx = free.shape
    n = ny * nx
    diag = step_m * 1.4142135623730951  # step_m * math.hypot(1, 1), as the graph's weights
    for k in range(n):
        dist[k] = np.inf
        pred[k] = -9999
    done = np.zeros(n, np.uint8)
    # A binary heap of (distance, push number, cell) entries; a cell's stale entries are skipped.
    cap = 16
    keys = np.empty(cap)
    nodes = np.empty(cap, np.int64)
    seqs = np.empty(cap, np.int64)
    seq = 0
    size = 1
    keys[0] = 0.0
    nodes[0] = source
    seqs[0] = 0
    dist[source] = 0.0
    while size > 0:
        d = keys[0]
        v = nodes[0]
        size -= 1
        keys[0] = keys[size]
        nodes[0] = nodes[size]
        seqs[0] = seqs[size]
        i = 0
        while True:  # sift down
            c = 2 * i + 1
            if c >= size:
                break
            if c + 1 < size and _heap_less(keys, seqs, c + 1, c):
                c += 1
            if not _heap_less(keys, seqs, c, i):
                break
            keys[i], keys[c] = keys[c], keys[i]
            nodes[i], nodes[c] = nodes[c], nodes[i]
            seqs[i], seqs[c] = seqs[c], seqs[i]
            i = c
        if done[v] or d > dist[v]:
            continue
        done[v] = 1
        r = v // nx
        col = v - r * nx
        for dr in range(-1, 2):
            rr = r + dr
            if rr < 0 or rr >= ny:
                continue
            for dc in range(-1, 2):
                cc = col + dc
                if (dr == 0 and dc == 0) or cc < 0 or cc >= nx:
                    continue
                if not (free[r, col] and free[rr, cc]):
                    continue
                u = rr * nx + cc
                if done[u]:
                    continue
                nd = d + (step_m if (dr == 0 or dc == 0) else diag)
                if nd < dist[u]:
                    dist[u] = nd
                    pred[u] = v
                    if size == cap:
                        cap *= 2
                        k2 = np.empty(cap)
                        n2 = np.empty(cap, np.int64)
                        s2 = np.empty(cap, np.int64)
                        k2[:size] = keys[:size]
                        n2[:size] = nodes[:size]
                        s2[:size] = seqs[:size]
                        keys = k2
                        nodes = n2
                        seqs = s2
                    keys[size] = nd
                    nodes[size] = u
                    seq += 1
                    seqs[size] = seq
                    i = size
                    size += 1
                    while i > 0:  # sift up
                        p = (i - 1) // 2
                        if not _heap_less(keys, seqs, i, p):
                            break
                        keys[i], keys[p] = keys[p], keys[i]
                        nodes[i], nodes[p] = nodes[p], nodes[i]
                        seqs[i], seqs[p] = seqs[p], seqs[i]
                        i = p
