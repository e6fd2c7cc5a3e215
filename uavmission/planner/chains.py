"""Chains of exactly K segments within the limits, found by a beam search.

Where a route's corners do not fit the segment limits (a corner sharper than
the turn limit, legs too short or too long, a start tucked behind an island),
the path is searched directly in the limits' own terms: from the start, each
step is a segment of a length in ``seg_length_m`` and a turn in
``seg_angle_deg`` (the first one a heading within the first-angle bounds)
whose samples are in open water; the last segment must close on the gate.
The search keeps the ``beam`` most promising chains per step, scored by the
length they would have if they went on along the shortest obstacle-free route
(the geodesic distance field from the gate, Dijkstra on the routing grid),
against a length goal when the timing asks for a longer path; chains that
face away from that route by more than the turns left allow are penalised.
Every candidate of a step is checked in one vectorised batch.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _compiled
from .seeding import _coarse, grid_routes

__all__ = ["GeodesicField", "search_chain"]


class GeodesicField:
    """Obstacle-free distance (m) to one goal over a routing mask, on blocks of ``f`` cells."""

    def __init__(self, mask: np.ndarray, terrain, f: int, goal: np.ndarray):
        self.t, self.f = terrain, f
        free = ~_coarse(mask, f)
        gr, gc = (int(v) // f for v in terrain.cell_index(*goal))
        free[gr, gc] = True
        nx = free.shape[1]
        dist = grid_routes(free, terrain.cell_m * f, gr * nx + gc)[0]
        self.dist = dist.reshape(free.shape)
        self.goal = np.asarray(goal, dtype=float)
        d = np.where(np.isfinite(self.dist), self.dist, np.nan)
        gy, gx = np.gradient(d)  # descent direction: minus the gradient
        self.gx, self.gy = np.nan_to_num(gx), np.nan_to_num(gy)

    def _rc(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.floor((p[..., 0] - self.t.east0_m) / (self.t.cell_m * self.f)).astype(np.int64)
        r = np.floor((p[..., 1] - self.t.north0_m) / (self.t.cell_m * self.f)).astype(np.int64)
        ny, nx = self.dist.shape
        return np.clip(r, 0, ny - 1), np.clip(c, 0, nx - 1)

    def at(self, p: np.ndarray) -> np.ndarray:
        """Distance to the goal from points ``p (..., 2)`` (inf where none)."""
        r, c = self._rc(p)
        return self.dist[r, c]

    def descent(self, p: np.ndarray) -> np.ndarray:
        """Heading (rad) of the shortest route at points ``p (..., 2)``."""
        r, c = self._rc(p)
        gx, gy = -self.gx[r, c], -self.gy[r, c]
        toward = np.arctan2(self.goal[1] - p[..., 1], self.goal[0] - p[..., 0])
        flat = (gx * gx + gy * gy) < 1e-12
        return np.where(flat, toward, np.arctan2(gy, gx))


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _free(mask: np.ndarray, terrain, a: np.ndarray, b: np.ndarray, spacing: float) -> np.ndarray:
    """Segments ``a``–``b`` ``(m, 2)`` with no blocked sample (``spacing`` apart): ``(m,)`` bool."""
    L = np.hypot(*(b - a).T)
    n_s = int(max(2, math.ceil(float(L.max(initial=0.0)) / spacing) + 1))
    out = np.empty(len(a), dtype=np.uint8)
    _compiled.kernels().segments_free(as_u8(mask), terrain.east0_m, terrain.north0_m, terrain.cell_m,
                                      np.ascontiguousarray(a, dtype=np.float64),
                                      np.ascontiguousarray(b, dtype=np.float64), np.linspace(0.0, 1.0, n_s), out)
    return out.astype(bool)


def as_u8(mask: np.ndarray) -> np.ndarray:
    """A 2-D mask as the C-contiguous uint8 array the kernels take (a bool mask is viewed, not copied)."""
    m = np.ascontiguousarray(mask)
    return m.view(np.uint8) if m.dtype == np.bool_ else m.astype(np.uint8, copy=False)


def search_chain(field: GeodesicField, mask: np.ndarray, start: np.ndarray, gate: np.ndarray, k: int,
                 seg: tuple[float, float], turn: tuple[float, float], first: tuple[float, float], spacing: float,
                 goal_m: float | None = None, beam: int = 160, n_turn: int = 9, n_len: int = 8) -> np.ndarray | None:
    """Points ``(k + 1, 2)`` (start, ..., gate) of a chain within the limits
    (lengths ``seg``, turns ``turn`` and first heading ``first`` in radians),
    its segments free on ``mask``, about ``goal_m`` long if given (else as
    short as found); None when the beam finds none."""
    t = field.t
    lo, hi = seg
    pad_t = 0.002 * (turn[1] - turn[0])
    pad_f = 0.002 * (first[1] - first[0]) if first[1] > first[0] else 0.0
    lens = lo * (hi / lo) ** np.linspace(0.0, 1.0, n_len) if hi > lo else np.array([lo])
    lens = np.clip(lens, lo * 1.0005, hi * 0.9995)
    pos = start[None, :].astype(float)
    head = np.zeros(1)
    trav = np.zeros(1)
    hist = [pos.copy()]
    for step in range(k - 1):
        if step == 0:
            hs = np.linspace(first[0] + pad_f, first[1] - pad_f, 4 * n_turn)[None, :]
        else:
            hs = head[:, None] + np.linspace(turn[0] + pad_t, turn[1] - pad_t, n_turn)[None, :]
        H = np.repeat(hs[:, :, None], lens.size, axis=2)  # (B, nh, nl)
        Ls = np.broadcast_to(lens, H.shape)
        P = pos[:, None, None, :] + Ls[..., None] * np.stack([np.cos(H), np.sin(H)], axis=-1)
        parent = np.broadcast_to(np.arange(pos.shape[0])[:, None, None], H.shape).ravel()
        H, Ls, P = H.ravel(), Ls.ravel(), P.reshape(-1, 2)
        rem = k - 1 - step  # segments after this one
        ok = np.hypot(*(gate - P).T) <= rem * hi * 0.999
        ok &= np.isfinite(field.at(P))
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            return None
        good = _free(mask, t, pos[parent[idx]], P[idx], spacing)
        idx = idx[good]
        if idx.size == 0:
            return None
        T = trav[parent[idx]] + Ls[idx]
        est = T + field.at(P[idx])
        score = np.abs(est - goal_m) if goal_m is not None else est
        # Facing away from the route by more than the turns left can undo costs a detour.
        off = np.abs(_wrap(field.descent(P[idx]) - H[idx]))
        room = rem * max(abs(turn[0]), abs(turn[1]))
        score = score + np.maximum(off - room, 0.0) * lo * 4.0
        keep = _diverse(P[idx], H[idx], score, beam, t.cell_m)
        sel = idx[keep]
        pos, head, trav = P[sel], H[sel], T[keep]
        hist = [h[parent[sel]] for h in hist] + [pos.copy()]
    return _close(field, mask, hist, head, trav, gate, k, seg, turn, first, spacing, goal_m)


def _diverse(P: np.ndarray, H: np.ndarray, score: np.ndarray, beam: int, cell: float) -> np.ndarray:
    """The best ``beam`` candidates, one per (cell, heading bin)."""
    key = (np.floor(P[:, 0] / (2 * cell)).astype(np.int64) * 1_000_003
           + np.floor(P[:, 1] / (2 * cell)).astype(np.int64)) * 37 + np.floor((H % (2 * np.pi)) / 0.17).astype(np.int64)
    order = np.argsort(score, kind="stable")
    _, first = np.unique(key[order], return_index=True)
    picked = order[np.sort(first)]
    picked = picked[np.argsort(score[picked], kind="stable")]
    return picked[:beam]


def _close(field, mask, hist, head, trav, gate, k, seg, turn, first, spacing, goal_m):
    """The chains whose last segment closes on the gate within the limits; the best of them."""
    t = field.t
    pos = hist[-1]
    d = gate[None, :] - pos
    L = np.hypot(d[:, 0], d[:, 1])
    h = np.arctan2(d[:, 1], d[:, 0])
    ok = (L >= seg[0]) & (L <= seg[1])
    if k == 1:
        mid = 0.5 * (first[0] + first[1])
        x = mid + _wrap(h - mid)
        ok &= (x >= first[0]) & (x <= first[1])
    else:
        tr = _wrap(h - head)
        ok &= (tr >= turn[0]) & (tr <= turn[1])
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return None
    idx = idx[_free(mask, t, pos[idx], np.repeat(gate[None], idx.size, 0), spacing)]
    if idx.size == 0:
        return None
    total = trav[idx] + L[idx]
    if goal_m is not None:
        short = total < goal_m
        score = np.where(short, 1e9 + goal_m - total, total - goal_m)
    else:
        score = total
    b = int(idx[np.argmin(score)])
    return np.vstack([h_[b] for h_ in hist] + [gate])
