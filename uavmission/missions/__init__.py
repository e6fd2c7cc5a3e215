"""Stage 4, the missions: typed MAVLink mission items (:mod:`.items`), vehicle
profiles (:mod:`.profiles`), the file formats QGroundControl and Mission Planner
read (:mod:`.formats`) and the export of a plan directory (:mod:`.export`).

Nothing here imports the planner (numba): ``link`` and ``validate`` build on it.
"""
