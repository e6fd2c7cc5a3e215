"""Keeping a flying team on its common arrival time: :mod:`.schedule` (where each UAV stands
against its plan, the speed that brings it back), :mod:`.live` (the loop over the MAVLink link)."""
