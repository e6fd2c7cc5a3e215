"""Differential Evolution of the paper's section 3.2.

DE/rand/1/bin with the "hyper-triangle" donor of eq. (19)::

    V_i = donor_i + F (X_r1 - X_r2),
    donor_i = sum_m (lambda_m / sum lambda) X_rm,  lambda_m ~ U[0, 1], m = 1..3

with ``r1, r2, r3`` distinct and different from ``i``; binomial crossover,
eq. (17), and selection by ``<=``, eq. (18).

Reading of eq. (17): the forced index ``k`` is "chosen once for all ``N_p``
members of the population", i.e. one ``k`` per generation, shared by every
trial vector of that generation (not one per member as in Storn's DE).

Bounds are kept by bouncing: a trial component outside ``[low, high]`` is
put halfway between the violated bound and the parent's value, so the
population does not pile up on the bounds.

The paper's separate random sequence per operation becomes independent
``numpy.random.Generator`` streams spawned from one ``SeedSequence``: the
initial population, the triplets, the donor weights, the crossover draws and
the crossover index each have their own stream.  The same seed gives the
same result bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator, Protocol

import numpy as np


class Problem(Protocol):
    """What the solver needs: bounds and a batch evaluation."""

    lower: np.ndarray  # (n_var,)
    upper: np.ndarray  # (n_var,)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``X (pop, n_var)`` → ``(cost (pop,), feasible (pop,) bool)``."""


@dataclass(frozen=True)
class Generation:
    """State after one generation (``nit = 0`` is the initial population)."""

    nit: int
    nfev: int
    best: float
    worst: float
    any_feasible: bool


@dataclass(frozen=True)
class MaxGenerations:
    """Termination: stop after ``n`` generations."""

    n: int

    def done(self, gen: Generation) -> bool:
        return gen.nit >= self.n


class Stagnation:
    """Termination: stop after ``n`` generations, or after ``patience``
    generations in a row without a lower best cost (the refinement of a
    constructed plan, which rarely improves on it, stops early)."""

    def __init__(self, n: int, patience: int):
        self.n, self.patience = int(n), int(patience)
        self._best, self._since = float("inf"), 0

    def done(self, gen: Generation) -> bool:
        if gen.best < self._best - 1e-12:
            self._best, self._since = gen.best, 0
        else:
            self._since += 1
        return gen.nit >= self.n or self._since > self.patience


@dataclass(frozen=True, eq=False)
class DEResult:
    """Typed result, after :func:`scipy.optimize.differential_evolution`.

    ``best_history`` and ``worst_history`` have shape ``(nit + 1,)``: the
    best and worst cost of the population at every generation, the initial
    one first (the paper's Fig. 7).
    """

    x: np.ndarray
    fun: float
    feasible: bool
    success: bool
    message: str
    nit: int
    nfev: int
    first_feasible_generation: int | None
    best_history: np.ndarray
    worst_history: np.ndarray
    population: np.ndarray = field(repr=False)
    population_cost: np.ndarray = field(repr=False)
    population_feasible: np.ndarray = field(repr=False)


STREAMS = ("init", "triplet", "donor", "crossover", "index")


class DifferentialEvolution:
    """The solver: create, then :meth:`step` or iterate, or :meth:`solve`.

    Parameters
    ----------
    problem : Problem
    population : int
        Number of individuals, ``>= 4`` (each needs three others).
    F : float
        Scaling of the difference vector, in ``(0, 2]``.
    Cr : float
        Crossover probability, in ``[0, 1]``.
    seed : int
        Seed of every random stream, ``>= 0``.
    repair : callable, optional
        ``repair(X (pop, n_var)) -> (pop, n_var)`` applied to the initial
        population and to every trial vector before evaluation (within the
        bounds); the repaired vectors are the ones kept.  None: the paper's DE.
    repair_once_feasible : bool
        Repair only once the population holds a feasible individual (the
        paper's DE finds feasible geometry fastest with free timing; the
        repair then synchronises it).
    initial : ndarray, shape (k, n_var), optional
        Starting points that replace the first ``k <= population`` members of
        the random initial population (drawn all the same, so the streams stay).
    """

    def __init__(self, problem: Problem, *, population: int = 50, F: float = 1.05,
                 Cr: float = 0.85, seed: int = 0, repair: Callable[[np.ndarray], np.ndarray] | None = None,
                 repair_once_feasible: bool = False, initial: np.ndarray | None = None):
        lower = np.asarray(problem.lower, dtype=float)
        upper = np.asarray(problem.upper, dtype=float)
        if lower.ndim != 1 or lower.shape != upper.shape:
            raise ValueError(f"bounds must be two arrays of shape (n_var,); got {lower.shape} and {upper.shape}")
        if np.any(lower > upper) or not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise ValueError("every bound must be finite with lower <= upper")
        if not (isinstance(population, (int, np.integer)) and population >= 4):
            raise ValueError(f"population = {population!r}: must be an integer >= 4")
        if not (0.0 < F <= 2.0):
            raise ValueError(f"F = {F!r}: must lie in (0, 2]")
        if not (0.0 <= Cr <= 1.0):
            raise ValueError(f"Cr = {Cr!r}: must lie in [0, 1]")
        if not (isinstance(seed, (int, np.integer)) and seed >= 0):
            raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
        self.problem = problem
        self.lower, self.upper = lower, upper
        self.np_, self.F, self.Cr, self.seed = int(population), float(F), float(Cr), int(seed)
        children = np.random.SeedSequence(self.seed).spawn(len(STREAMS))
        self._rng = {name: np.random.Generator(np.random.PCG64(s)) for name, s in zip(STREAMS, children)}
        n_var = lower.size
        self.repair = repair
        self.first_feasible: int | None = None  # generation of the first feasible member
        self.repair_once_feasible = bool(repair_once_feasible)
        X0 = lower + self._rng["init"].random((self.np_, n_var)) * (upper - lower)
        if initial is not None:
            initial = np.clip(np.atleast_2d(np.asarray(initial, dtype=float)), lower, upper)
            if initial.shape[1] != n_var or initial.shape[0] > self.np_:
                raise ValueError(f"initial points have shape {initial.shape}; at most ({self.np_}, {n_var}) fit")
            X0[:initial.shape[0]] = initial
        self.X = self._repaired(X0)
        self.cost, self.feas = self._evaluate(self.X)
        self.nfev = self.np_
        self.nit = 0
        self.first_feasible = 0 if self.feas.any() else None
        self.best_history = [float(self.cost.min())]
        self.worst_history = [float(self.cost.max())]

    def _repaired(self, X: np.ndarray) -> np.ndarray:
        if self.repair is None or (self.repair_once_feasible and self.first_feasible is None):
            return X
        return np.clip(self.repair(X), self.lower, self.upper)

    def _evaluate(self, X):
        cost, feas = self.problem.evaluate(X)
        cost = np.asarray(cost, dtype=float)
        if not np.all(np.isfinite(cost)):
            raise FloatingPointError("the cost returned a non-finite value")
        return cost, np.asarray(feas, dtype=bool)

    @property
    def generation(self) -> Generation:
        return Generation(self.nit, self.nfev, self.best_history[-1], self.worst_history[-1],
                          self.first_feasible is not None)

    def step(self) -> Generation:
        """Run one generation: mutation, crossover, bounds, selection."""
        X, NP = self.X, self.np_
        n_var = X.shape[1]
        # Triplets: three distinct members other than i, in random order.
        keys = self._rng["triplet"].random((NP, NP))
        np.fill_diagonal(keys, np.inf)
        r = np.argsort(keys, axis=1)[:, :3]
        Xr = X[r]  # (NP, 3, n_var)
        lam = self._rng["donor"].random((NP, 3))
        s = lam.sum(axis=1, keepdims=True)
        lam = np.where(s > 0, lam / np.where(s > 0, s, 1.0), 1.0 / 3.0)
        donor = np.einsum("pm,pmv->pv", lam, Xr)
        V = donor + self.F * (Xr[:, 0] - Xr[:, 1])
        take = self._rng["crossover"].random((NP, n_var)) <= self.Cr
        take[:, int(self._rng["index"].integers(n_var))] = True
        U = np.where(take, V, X)
        lo, hi = self.lower, self.upper
        U = np.where(U < lo, 0.5 * (lo + X), U)
        U = self._repaired(np.where(U > hi, 0.5 * (hi + X), U))
        cost_u, feas_u = self._evaluate(U)
        self.nfev += NP
        better = cost_u <= self.cost
        self.X = np.where(better[:, None], U, X)
        self.cost = np.where(better, cost_u, self.cost)
        self.feas = np.where(better, feas_u, self.feas)
        self.nit += 1
        if self.first_feasible is None and self.feas.any():
            self.first_feasible = self.nit
        self.best_history.append(float(self.cost.min()))
        self.worst_history.append(float(self.cost.max()))
        return self.generation

    def __iter__(self) -> Iterator[Generation]:
        while True:
            yield self.step()

    def solve(self, termination: MaxGenerations | Stagnation | int = 200,
              callback: Callable[[Generation], object] | None = None) -> DEResult:
        """Run until ``termination``; ``callback(gen)`` after each generation
        (return ``True`` to stop early)."""
        if isinstance(termination, (int, np.integer)):
            if termination < 0:
                raise ValueError(f"generations = {termination}: must be >= 0")
            termination = MaxGenerations(int(termination))
        gen = self.generation
        stopped = False
        while not termination.done(gen):
            gen = self.step()
            if callback is not None and callback(gen) is True:
                stopped = True
                break
        stagnated = isinstance(termination, Stagnation) and not stopped and gen.nit < termination.n
        return self.result(stopped_early=stopped, stagnated=stagnated)

    def result(self, stopped_early: bool = False, stagnated: bool = False) -> DEResult:
        # Prefer the cheapest feasible individual; cost order decides among equals.
        order = np.lexsort((self.cost, ~self.feas))
        i = int(order[0])
        feasible = bool(self.feas[i])
        if stopped_early:
            msg = f"stopped by the callback after {self.nit} generations"
        elif stagnated:
            msg = f"stopped after {self.nit} generations, the last of them without a better best"
        else:
            msg = f"maximum number of generations ({self.nit}) reached"
        msg += "; best individual is feasible" if feasible else "; no feasible individual found"
        return DEResult(
            x=self.X[i].copy(), fun=float(self.cost[i]), feasible=feasible, success=feasible,
            message=msg, nit=self.nit, nfev=self.nfev, first_feasible_generation=self.first_feasible,
            best_history=np.array(self.best_history), worst_history=np.array(self.worst_history),
            population=self.X.copy(), population_cost=self.cost.copy(),
            population_feasible=self.feas.copy(),
        )
