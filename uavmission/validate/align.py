"""Where a log's coordinated flight begins and ends, as recorded: the start that ``uavmission
start`` wrote (``start.json``) and the vehicles' reports of their targets reached (helpers of
:func:`.logs.log_timeline`)."""

from __future__ import annotations

import warnings

from ..errors import LogClockWarning
from ._util import _utc
from .plan import ValidationPlan

__all__ = ["recorded_start", "target_reached"]


def target_reached(plan: ValidationPlan, matched: dict, events: dict, clock: str,
                   t0: float | None) -> tuple[tuple[str, float], ...]:
    """Per matched UAV with one: its first MISSION_ITEM_REACHED of the target item, in time since
    the coordinated start (on the clock the tracks are on)."""
    out = []
    for j, (ls, _, _) in sorted(matched.items()):
        u = plan.uavs[j]
        t = ls.reached_t_log_s[ls.reached_seq == u.start_seq + 2 * u.n_leg - 1]
        if t.size == 0 or (clock == "boot" and j not in events):
            continue
        out.append((u.name, float(t[0] - t0) if clock == "log" else float(ls.boot_time(float(t[0])) - events[j][1])))
    return tuple(out)


def recorded_start(flog, matched: dict, start_utc_s: float | None, start_source: str) -> float | None:
    """The recorded coordinated start (``start.json``'s go time, or ``--started-at``) when it lies
    within the time of the log ``flog`` (a :class:`.logs.FlightLog`; a telemetry log's clock is
    UTC), else None with a warning."""
    if start_utc_s is None:
        return None
    lo = min(float(ls.t_log_s[0]) for ls, _, _ in matched.values())
    hi = max(float(ls.t_log_s[-1]) for ls, _, _ in matched.values())
    if flog.kind in ("tlog", "ulog") and lo - 60.0 <= start_utc_s <= hi:
        return float(start_utc_s)
    warnings.warn(f"{flog.path}: the start in {start_source} ({_utc(start_utc_s)}) is not within the log "
                  f"({_utc(lo)} to {_utc(hi)}); aligned on the vehicles' start events instead", LogClockWarning,
                  stacklevel=4)
    return None
