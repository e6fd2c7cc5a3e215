"""The conditions of each run, drawn from a :class:`~.config.SweepConfig`.

One seed drives every random stream: batch ``b`` (runs ``b·batch_runs``
onwards) draws from ``SeedSequence(seed, spawn_key=(b,))``, so a run's
conditions depend only on the seed, the batch size and its index, never on
which worker flies it or in what order (bit-identical for any number of
workers).  That sequence spawns two children: the conditions (below, in a
fixed order) and the gusts (one normal vector per run and step, drawn as the
batch is flown; both coordinator modes fly the same gusts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import Range, SweepConfig
from .team import Team, default_turn_rate_deg_s

__all__ = ["Draws", "draw", "batch_streams"]


@dataclass(frozen=True, eq=False)
class Draws:
    """One batch's conditions: ``R`` runs of ``J`` UAVs."""

    run: np.ndarray              # (R,) global run index
    wind_speed_m_s: np.ndarray   # (R,)
    wind_from_deg: np.ndarray    # (R,)
    wind_e_m_s: np.ndarray       # (R,) the mean wind vector (where it blows to)
    wind_n_m_s: np.ndarray       # (R,)
    gust_sigma_m_s: np.ndarray   # (R,)
    skew_s: np.ndarray           # (R, J) release time against the team's start
    bias_m_s: np.ndarray         # (R, J) airspeed tracking error
    tau_s: np.ndarray            # (R, J) airspeed response time constant
    accept_m: np.ndarray         # (R, J) acceptance radius the vehicle switches at
    turn_deg_s: np.ndarray       # (R, J) turn-rate limit

    @property
    def n_runs(self) -> int:
        return int(self.run.size)


def batch_streams(seed: int, batch: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """``(conditions, gusts)`` seed sequences of batch ``batch``."""
    a, b = np.random.SeedSequence(seed, spawn_key=(batch,)).spawn(2)
    return a, b


def _uniform(rng: np.random.Generator, r: Range, shape) -> np.ndarray:
    # Always one draw per value, constant or not: a range made constant does not shift the other streams.
    u = rng.random(shape)
    return r.lo + (r.hi - r.lo) * u


def draw(cfg: SweepConfig, team: Team, batch: int) -> Draws:
    """The conditions of batch ``batch`` (its runs: ``batch·batch_runs`` up to ``runs``)."""
    first = batch * cfg.batch_runs
    R = min(cfg.batch_runs, cfg.runs - first)
    J = team.n_uav
    rng = np.random.default_rng(batch_streams(cfg.seed, batch)[0])
    speed = _uniform(rng, cfg.wind_speed_m_s, R)
    frm = _uniform(rng, cfg.wind_from_deg, R)
    gust = _uniform(rng, cfg.gust_sigma_m_s, R)
    skew = _uniform(rng, cfg.start_skew_s, (R, J))
    bias = cfg.airspeed_bias_sigma_m_s * rng.standard_normal((R, J))
    tau = _uniform(rng, cfg.airspeed_response_s, (R, J))
    prof = cfg.profile(team.profile)
    acc = _uniform(rng, prof.acceptance_radius_m or Range(team.acceptance_radius_m, team.acceptance_radius_m), (R, J))
    turn_default = default_turn_rate_deg_s(team)
    turn = _uniform(rng, prof.turn_rate_deg_s or Range(turn_default, turn_default), (R, J))
    b = np.radians(frm)
    return Draws(run=np.arange(first, first + R), wind_speed_m_s=speed, wind_from_deg=frm,
                 wind_e_m_s=-speed * np.sin(b), wind_n_m_s=-speed * np.cos(b), gust_sigma_m_s=gust,
                 skew_s=skew, bias_m_s=bias, tau_s=tau, accept_m=acc, turn_deg_s=turn)


def n_batches(cfg: SweepConfig) -> int:
    return int(math.ceil(cfg.runs / cfg.batch_runs))
