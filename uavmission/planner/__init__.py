"""Stage 3, the planner: the paper's cost (f1…f5), Differential Evolution,
the time-on-target refinement and the simulated timeline.

``problem`` (:mod:`.cost`, numba kernels in :mod:`._kernels`) is separate
from the algorithm (:mod:`.de`) and from the termination rule; :mod:`.run`
ties them together (:func:`plan`), :mod:`.output` turns a :class:`Plan` into
the plan-directory document and files.

``Plan``, ``check_points`` and ``plan`` are :mod:`.run`'s, imported on first
use: importing a light module of this package (:mod:`.image_worker`,
:mod:`.plots`) does not load the optimiser, scipy or pydantic.
"""

__all__ = ["Plan", "check_points", "plan"]


def __getattr__(name: str):
    if name in __all__:
        from . import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
