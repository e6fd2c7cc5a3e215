"""The image worker (``planner/image_worker.py``): the PNGs a second process
draws are the bytes this process draws, and a failing worker costs nothing
but its time."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from uavmission.planner import image_worker, plots
from uavmission.planner.image_worker import ImageWorker, convergence_title, plot_view, render
from uavmission.planner.run import plan
from uavmission.scenario import load_scenario, resolve

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def quick_plan():
    sc = resolve(load_scenario(ROOT / "missions" / "paper-case1.toml"))
    return plan(sc, generations=5)


def _drawn_here(p) -> dict[str, bytes]:
    out = {}
    for name, draw in (("map.png", lambda b: plots.plot_map(p, b)),
                       ("convergence.png", lambda b: plots.plot_convergence(p.result, b, title=convergence_title(p))),
                       ("profile.png", lambda b: plots.plot_profile(p, b))):
        buf = io.BytesIO()
        draw(buf)
        out[name] = buf.getvalue()
    return out


def test_the_worker_draws_the_same_bytes_as_this_process(quick_plan, tmp_path, monkeypatch):
    monkeypatch.setenv("UAVMISSION_IMAGE_WORKER", "1")
    worker = ImageWorker.start()
    try:
        assert worker._proc is not None
        worker.submit(quick_plan)
        worker._sender.join(60)  # as in `plan`, which writes its other files first: the request is sent
        with monkeypatch.context() as m:  # drawing here would fail: the bytes must come from the child
            m.setattr(image_worker, "render", lambda *a, **k: pytest.fail("drawn here, not by the worker"))
            for name in ("map.png", "convergence.png", "profile.png"):
                worker.png(name, tmp_path / name)
        assert worker._proc is not None and worker._proc.returncode == 0
    finally:
        worker.close()
    here = _drawn_here(quick_plan)
    assert render(plot_view(quick_plan), convergence_title(quick_plan)) == here
    for name, data in here.items():
        assert (tmp_path / name).read_bytes() == data, name


def test_a_dead_worker_leaves_the_drawing_to_this_process(quick_plan, tmp_path, monkeypatch):
    monkeypatch.setenv("UAVMISSION_IMAGE_WORKER", "1")
    worker = ImageWorker.start()
    worker._proc.kill()
    worker.submit(quick_plan)
    worker.png("map.png", tmp_path / "map.png")
    worker.png("convergence.png", tmp_path / "convergence.png")
    worker.close()
    here = _drawn_here(quick_plan)
    assert (tmp_path / "map.png").read_bytes() == here["map.png"]
    assert (tmp_path / "convergence.png").read_bytes() == here["convergence.png"]


def test_no_worker_when_turned_off(monkeypatch):
    monkeypatch.setenv("UAVMISSION_IMAGE_WORKER", "0")
    worker = ImageWorker.start()
    assert worker._proc is None
    worker.close()


@pytest.mark.parametrize("scenario, dem", [("paper-case1.toml", None), ("unseen-lisbon.toml", "LisbonElevation.tif"),
                                           ("unseen-vestfold.toml", "vestfold.tif")])
def test_the_map_frames_the_flight(scenario, dem, monkeypatch, tmp_path):
    """map.png's axis limits frame the flight, not the terrain: the bounding box of the starts,
    paths and target fills at least half of each axis (a 340 x 530 km DEM under a 20 km flight
    was one blob), and every waypoint is on the map."""
    from conftest import find_shared_data

    if dem is not None:
        find_shared_data("dem", dem)
    p = plan(resolve(load_scenario(ROOT / "missions" / scenario)))
    figs = []
    monkeypatch.setattr(plots, "save_png", lambda fig, path, **kw: figs.append(fig))
    plots.plot_map(p, tmp_path / "map.png")
    ax = figs[0].axes[0]
    (w, e), (s, n) = ax.get_xlim(), ax.get_ylim()
    pts = np.vstack([p.paths.waypoints_m.reshape(-1, 2), p.scenario.target_m[None]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert (lo >= [w, s]).all() and (hi <= [e, n]).all()
    fill = (hi - lo) / [e - w, n - s]
    assert (fill >= 0.5).all(), (scenario, fill)


def test_the_worker_waits_for_a_free_cpu_now_not_for_the_minutes_load_average(monkeypatch):
    """The worker starts when a CPU is free at this moment (Linux: the runnable count), so a
    plan run just after another command still gets it; with every CPU busy it does not start."""
    import os
    import subprocess
    import sys
    import time

    from uavmission.planner import image_worker

    monkeypatch.delenv("UAVMISSION_IMAGE_WORKER", raising=False)
    if image_worker._others_running() is None or len(os.sched_getaffinity(0)) < 2:
        pytest.skip("no runnable count here")
    monkeypatch.setattr(os, "getloadavg", lambda: (5.0, 5.0, 5.0))  # a busy minute behind us
    # (a few looks: another test may hold a CPU for a moment)
    assert any(image_worker._cpu_free("") or time.sleep(0.05) for _ in range(40))
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in os.sched_getaffinity(0)]
    try:
        time.sleep(0.5)
        assert not image_worker._cpu_free("")
    finally:
        for h in hogs:
            h.kill()
            h.wait()
