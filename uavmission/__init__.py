"""uavmission: coordinated multi-UAV path planning (Differential Evolution)
and mission generation for ArduPilot and PX4.

The flow is scenario → terrain → planner → simulator → outputs; see DESIGN.md.
"""

__version__ = "0.1.0"

from .errors import UavMissionError  # noqa: E402,F401
