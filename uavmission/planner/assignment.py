"""The minimum-cost assignment of UAVs to approach slots.

The Hungarian algorithm with potentials (Kuhn–Munkres, O(n² m)), the inner
loop vectorised over the columns.  It gives the same optimum as
``scipy.optimize.linear_sum_assignment``, which would cost a plan command a
third of a second of imports for matrices of at most a few dozen rows.
"""

from __future__ import annotations

import numpy as np

__all__ = ["min_cost_assignment"]


def min_cost_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cost (n, m)`` with ``n <= m``, finite → ``(rows (n,), cols (n,))``: row ``rows[i]``
    takes column ``cols[i]``, distinct columns, the sum of their costs least (rows in order)."""
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ValueError(f"cost must be 2-D, got shape {c.shape}")
    transposed = c.shape[0] > c.shape[1]
    if transposed:
        c = c.T
    n, m = c.shape
    if not np.all(np.isfinite(c)):
        raise ValueError("cost holds non-finite entries")
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, dtype=np.int64)  # p[j]: the row (1-based) holding column j; 0: free
    way = np.zeros(m + 1, dtype=np.int64)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = p[j0]
            cur = c[i0 - 1] - u[i0] - v[1:]
            free = ~used[1:]
            better = free & (cur < minv[1:])
            minv[1:] = np.where(better, cur, minv[1:])
            way[1:] = np.where(better, j0, way[1:])
            cand = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            # The used columns' rows rise by delta, the columns fall by it, the others' slack shrinks.
            u[p[used]] += delta
            v[used] -= delta
            minv[1:] = np.where(free, minv[1:] - delta, minv[1:])
            j0 = j1
            if p[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    cols_of_row = np.empty(n, dtype=np.int64)
    for j in range(1, m + 1):
        if p[j]:
            cols_of_row[p[j] - 1] = j - 1
    rows = np.arange(n)
    if transposed:
        order = np.argsort(cols_of_row)
        return cols_of_row[order], rows[order]
    return rows, cols_of_row
