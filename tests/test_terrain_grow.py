"""The grown obstacles without scipy (``terrain._grown``) are the distance
transform's, cell for cell: on every scenario of the project and on random
grids, cell sizes and margins."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from uavmission.errors import TerrainError
from uavmission.scenario import load_scenario, resolve
from uavmission.terrain import _grown, build_terrain

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "missions").glob("*.toml"))


def _edt(solid, cell, margin):
    return ndimage.distance_transform_edt(~solid, sampling=cell) <= margin


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_the_scenarios_obstacles_are_the_distance_transforms(path):
    sc = resolve(load_scenario(path))
    try:
        terrain = build_terrain(sc)
    except TerrainError as exc:  # e.g. a DEM of ../shared/data that is not here
        pytest.skip(f"{path.name}: {exc}")
    growth = sc.doc.flight.margin_m + 0.5 * math.sqrt(2.0) * terrain.cell_m
    for alt in set(float(a) for a in sc.alt_m):
        solid = terrain.solid(alt, sc.doc.flight.vertical_clearance_m)
        if not solid.any():
            continue
        grown = _grown(solid, terrain.cell_m, growth)
        if grown is not None:
            assert np.array_equal(grown, _edt(solid, terrain.cell_m, growth))
        assert np.array_equal(terrain.obstacles(alt, sc.doc.flight.vertical_clearance_m, growth),
                              _edt(solid, terrain.cell_m, growth))


def test_random_grids_cells_and_margins():
    rng = np.random.default_rng(7)
    for _ in range(300):
        ny, nx = rng.integers(1, 60, size=2)
        solid = rng.random((ny, nx)) < rng.choice([0.002, 0.02, 0.2])
        solid[rng.integers(ny), rng.integers(nx)] = True
        cell = float(rng.choice([1.0, 7.3, 25.0, 100.0, 33.333333333333336, rng.uniform(0.5, 200.0)]))
        # Margins on and beside the distances that occur (sqrt(k) cells), and random ones.
        k = int(rng.integers(0, 200))
        margin = float(rng.choice([math.sqrt(k) * cell, math.sqrt(k) * cell * (1 + 1e-15),
                                   rng.uniform(0.0, 30.0) * cell]))
        grown = _grown(solid, cell, margin)
        assert grown is not None
        assert np.array_equal(grown, _edt(solid, cell, margin)), (ny, nx, cell, margin)
