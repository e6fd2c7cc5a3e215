"""The planner's compiled entry points (``planner/_compiled.py``): the
ahead-of-time module computes what numba's JIT dispatchers compute, bit for
bit, and the commands load only what they use."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavmission.planner import _compiled, _kernels
from uavmission.planner.cost import CoordinationProblem
from uavmission.scenario import load_scenario, resolve
from uavmission.terrain import build_terrain

ROOT = Path(__file__).resolve().parent.parent


def _problem(case: int) -> CoordinationProblem:
    sc = resolve(load_scenario(ROOT / "missions" / f"paper-case{case}.toml"))
    return CoordinationProblem(sc, build_terrain(sc))


@pytest.mark.parametrize("case", [1, 4])
@pytest.mark.parametrize("wind", [(0.0, 0.0), (3.0, -2.5)])
def test_ahead_of_time_kernels_are_the_jit_kernels_bit_for_bit(case, wind):
    k = _compiled.kernels()
    if k.kind != "aot":
        pytest.skip("no ahead-of-time build here (no C compiler?): the planner runs the JIT itself")
    P = _problem(case)
    rng = np.random.default_rng(case)
    X = P.lower + rng.random((500, P.n_var)) * (P.upper - P.lower)
    t = P.terrain
    head = (X, P.starts, P.target, P.v0, P.vf, P.n_free)
    args = (*head, P.masks, t.east0_m, t.north0_m, t.cell_m, P.sample_spacing_m, P.sample_penalty,
            P.path_penalty, P.d_safe_m, P.terminal_radius_m, P.dt_s, *wind)
    for name, extra, shape in (("population_terms", args, (len(X), 5)),
                               ("retime_population", (*head, P.vmin, P.vmax, 48, *wind), X.shape),
                               ("population_spread", (*head, *wind), (len(X),))):
        a, b = np.empty(shape), np.empty(shape)
        getattr(k, name)(*extra, a)
        getattr(_kernels, name)(*extra, b)
        assert np.array_equal(a, b), name
    n_wp = P.n_free + 2
    wa, wb = np.empty((P.n_uav, n_wp, 2)), np.empty((P.n_uav, n_wp, 2))
    va, vb = np.empty((P.n_uav, n_wp)), np.empty((P.n_uav, n_wp))
    k.decode_one(X[7], P.starts, P.target, P.v0, P.vf, P.n_free, wa, va)
    _kernels.decode_one(X[7], P.starts, P.target, P.v0, P.vf, P.n_free, wb, vb)
    assert np.array_equal(wa, wb) and np.array_equal(va, vb)


def test_a_loaded_module_is_loaded_once():
    _compiled.ensure_loaded()
    assert _compiled.ensure_loaded() == 0.0
    assert _compiled.kernels() is _compiled.kernels()


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "; import sys; print(' '.join(sys.modules))"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return set(out.stdout.split())


@pytest.mark.parametrize("argv", [["--version"], ["plan", "--help"]])
def test_version_and_help_load_no_heavy_library(argv):
    loaded = _modules_after("from uavmission.cli.main import cli\ntry:\n cli.main(%r, standalone_mode=False)\n"
                            "except SystemExit: pass" % (argv,))
    heavy = {"numpy", "scipy", "numba", "pydantic", "matplotlib", "pyproj", "rasterio", "pymavlink"}
    assert not heavy & {m.split(".")[0] for m in loaded}


def test_planning_with_the_ahead_of_time_module_does_not_import_numba():
    if _compiled.kernels().kind != "aot":
        pytest.skip("no ahead-of-time build here")
    loaded = _modules_after(
        "from uavmission.scenario import load_scenario, resolve; from uavmission.planner.run import plan; "
        f"plan(resolve(load_scenario({str(ROOT / 'missions' / 'paper-case1.toml')!r})), generations=2)")
    assert "numba" not in loaded
