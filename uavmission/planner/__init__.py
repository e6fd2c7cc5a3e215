"""Stage 3, the planner: the paper's cost (f1…f5), Differential Evolution,
the time-on-target refinement and the simulated timeline.

``problem`` (:mod:`.cost`, numba kernels in :mod:`._kernels`) is separate
from the algorithm (:mod:`.de`) and from the termination rule; :mod:`.run`
ties them together (:func:`plan`), :mod:`.output` turns a :class:`Plan` into
the plan-directory document and files.
"""

from .run import Plan, check_points, plan  # noqa: F401
