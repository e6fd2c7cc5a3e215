"""The planner's compiled entry points (``uavmission/_compiled.py``): the
ahead-of-time module computes what numba's JIT dispatchers compute, bit for
bit, and the commands load only what they use."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uavmission import _compiled
from uavmission.planner import _kernels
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
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys; print(' '.join(sys.modules))"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return set(out.stdout.split())


@pytest.mark.parametrize("argv", [["--version"], ["plan", "--help"]])
def test_version_and_help_load_no_heavy_library(argv):
    loaded = _modules_after("from uavmission.cli.main import cli\ntry:\n cli.main(%r, standalone_mode=False)\n"
                            "except SystemExit: pass" % (argv,))
    heavy = {"numpy", "scipy", "numba", "pydantic", "matplotlib", "pyproj", "rasterio", "pymavlink"}
    assert not heavy & {m.split(".")[0] for m in loaded}


def test_planning_with_the_ahead_of_time_module_does_not_import_numba():
    """Nor scipy's sparse graphs (their import, with ``scipy.linalg``, was a tenth of a second of
    every ``plan``): the routes are searched by the compiled :func:`grid_dijkstra`."""
    if _compiled.kernels().kind != "aot":
        pytest.skip("no ahead-of-time build here")
    loaded = _modules_after(
        "from uavmission.scenario import load_scenario, resolve; from uavmission.planner.run import plan; "
        f"plan(resolve(load_scenario({str(ROOT / 'missions' / 'paper-case1.toml')!r})), generations=2)")
    assert not {"numba", "scipy.sparse", "scipy.linalg"} & loaded


def _grid_graph(free: np.ndarray, cell_m: float):
    """The 8-connected graph of the free cells ``(ny, nx)`` for scipy's ``csgraph.dijkstra``
    (how the planner searched its routes before :func:`grid_dijkstra`)."""
    from scipy import sparse

    ny, nx = free.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == dc == 0:
                continue
            r0, r1, c0, c1 = max(0, -dr), ny - max(0, dr), max(0, -dc), nx - max(0, dc)
            ok = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
            rows.append(idx[r0:r1, c0:c1][ok])
            cols.append(idx[r0 + dr:r1 + dr, c0 + dc:c1 + dc][ok])
            w.append(np.full(int(ok.sum()), cell_m * np.hypot(dr, dc)))
    return sparse.csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(ny * nx,) * 2)


@pytest.mark.parametrize("kind", ["discs", "coast", "noise"])
def test_grid_routes_are_scipys_shortest_routes(kind):
    """``seeding.grid_routes``: the route lengths are scipy's ``csgraph.dijkstra`` on the same
    grid graph, bit for bit, on obstacles of every shape; every predecessor is a step along a
    shortest route (its length plus the step is the cell's, exactly); unreachable cells have
    neither (inf, -9999), and the source is its own end."""
    from scipy.sparse import csgraph

    from uavmission.planner.seeding import grid_routes

    rng = np.random.default_rng({"discs": 1, "coast": 2, "noise": 3}[kind])
    for _ in range(25):
        ny, nx = (int(v) for v in rng.integers(8, 90, 2))
        yy, xx = np.mgrid[:ny, :nx]
        if kind == "discs":
            free = np.ones((ny, nx), bool)
            for _ in range(int(rng.integers(1, 7))):
                cy, cx, rad = rng.integers(0, ny), rng.integers(0, nx), rng.integers(2, 25)
                free &= (yy - cy) ** 2 + (xx - cx) ** 2 > rad ** 2
        elif kind == "coast":
            z = sum(np.sin(xx * rng.uniform(0.02, 0.3) + rng.uniform(0, 6))
                    * np.cos(yy * rng.uniform(0.02, 0.3) + rng.uniform(0, 6)) for _ in range(3))
            free = z < rng.uniform(-0.5, 1.0)
        else:
            free = rng.random((ny, nx)) > 0.35
        src = int(rng.integers(0, ny * nx))
        free.flat[src] = True
        cell_m = float(rng.choice([1.0, 12.5, 30.0, 92.6174]))
        ref = csgraph.dijkstra(_grid_graph(free, cell_m), directed=False, indices=src)
        dist, pred = grid_routes(free, cell_m, src)
        assert np.array_equal(dist, ref)
        assert pred[src] == -9999 and dist[src] == 0.0
        assert np.all(pred[~np.isfinite(dist)] == -9999)
        v = np.flatnonzero(np.isfinite(dist) & (np.arange(ny * nx) != src))
        u = pred[v]
        assert np.all(u >= 0)
        dr, dc = np.abs(u // nx - v // nx), np.abs(u % nx - v % nx)
        assert np.all((np.maximum(dr, dc) == 1) & free.flat[u] & free.flat[v])
        step = np.where((dr == 1) & (dc == 1), cell_m * np.hypot(1, 1), cell_m)
        assert np.array_equal(dist[u] + step, dist[v])


def test_the_compiled_flight_loop_is_its_plain_python_source_bit_for_bit(monkeypatch):
    """``fly_l1``'s time loop runs compiled; the same function as plain Python (its
    ``py_func``, with its helpers' too) flies every random team leg for leg to the same
    numbers, so the compiled module is the documented loop and nothing else."""
    from uavmission.flight import _l1_kernel, l1
    from uavmission.flight.wind import UniformWind

    for name in ("_len", "_l1_accel"):
        monkeypatch.setattr(_l1_kernel, name, getattr(_l1_kernel, name).py_func)
    compiled = _compiled.kernels().fly_l1_steps
    rng = np.random.default_rng(3)
    for _ in range(12):
        n = int(rng.integers(2, 6))
        pts = np.cumsum(rng.uniform(-900.0, 900.0, (n + 1, 2)) + [600.0, 0.0], axis=0)
        va = rng.uniform(14.0, 24.0, n)
        acc = rng.uniform(20.0, 90.0, n + 1)
        wind = UniformWind.from_metar(float(rng.uniform(0.0, 7.0)), float(rng.uniform(0.0, 360.0)))
        turns = l1.L1Turns()
        p, v, a = l1._legs_with_run_on(pts, va, acc, turns, None)
        args = (np.array(p), np.array(v), np.array(a), wind.east_m_s, wind.north_m_s, 4000.0,
                np.radians(turns.roll_limit_deg), 1.0 - np.exp(-0.1 / turns.roll_tau_s),
                turns.accel_m_s2 * 0.1, turns.period_s, turns.damping, 0.1)
        fast, slow = np.empty((2, len(p) - 1)), np.empty((2, len(p) - 1))
        compiled(*args, fast[0], fast[1])
        _l1_kernel.fly_l1_steps.py_func(*args, slow[0], slow[1])
        assert np.array_equal(fast, slow, equal_nan=True)
        assert np.all(np.isfinite(fast)) and np.all(np.diff(fast[0]) > 0)


def test_scipy_is_imported_without_the_numpy_submodules_it_never_uses():
    """``uavmission/_scipy.py``: planning imports scipy without ``numpy.f2py``,
    ``numpy.ma`` or ``numpy.testing`` (a tenth of a second of every command), and scipy's
    array-API clone of numpy still answers those names, with numpy's own modules; and the
    docstrings scipy marks with their array-API support keep their text and get the note, unparsed."""
    code = ("import uavmission._scipy, sys, numpy; from scipy import ndimage; "
            "late = [m for m in ('numpy.f2py', 'numpy.ma', 'numpy.testing', 'unittest') if m in sys.modules]; "
            "from scipy._lib.array_api_compat import numpy as clone; "
            "from scipy.optimize import least_squares; "
            "r = least_squares(lambda x: x - 2.0, numpy.zeros(2)); "
            "print(late, clone.ma is numpy.ma, clone.testing is numpy.testing, bool(abs(r.x - 2).max() < 1e-9)); "
            "d = ndimage.distance_transform_edt.__doc__; "
            "print(d.startswith('Exact Euclidean distance transform.'), 'Array API' in d)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["[]", "True", "True", "True", "True", "True"]


def test_export_and_validate_load_neither_numba_nor_the_planner(tmp_path):
    """The missions' turn timing flies the compiled flight loop: with the ahead-of-time module
    built, ``export`` and ``validate`` (new processes) still load neither numba nor the
    optimiser (the import contract of ``.importlinter`` at run time)."""
    if _compiled.kernels().kind != "aot":
        pytest.skip("no ahead-of-time build here")
    out = tmp_path / "plan"
    _modules_after("from uavmission.cli.main import cli\ntry:\n cli.main(%r, standalone_mode=False)\n"
                   "except SystemExit: pass" % (["plan", str(ROOT / "missions" / "paper-case1.toml"), "-o", str(out),
                                                  "--no-images", "-q"],))
    for argv in (["export", str(out), "--vehicle", "arduplane", "-o", str(tmp_path / "m"), "-q"],
                 ["validate", str(out), "-q"]):
        loaded = _modules_after("from uavmission.cli.main import cli\ntry:\n cli.main(%r, standalone_mode=False)\n"
                                "except SystemExit: pass" % (argv,))
        assert not {"numba", "uavmission.planner"} & loaded, argv
        assert "uavmission.flight.l1" in loaded, argv
    assert list((tmp_path / "m").glob("*.waypoints")), "export wrote no mission"


def _cell_peaks_numpy(z: np.ndarray, rows: np.ndarray, cols: np.ndarray, jac, u: np.ndarray) -> np.ndarray:
    """The lattice of ``dem_peaks.cell_peaks`` in numpy (what it was before it was compiled), one
    sample of every cell at a time; ``-inf`` where no sample is on the DEM."""
    ny, nx = rows.shape
    ny_px, nx_px = z.shape
    out = np.full((ny, nx), -np.inf)
    flat = z.ravel()
    r, c, v = (np.empty((ny, nx)) for _ in range(3))
    ok, ok_c = np.empty((ny, nx), bool), np.empty((ny, nx), bool)
    idx = np.empty((ny, nx), np.int64)
    for ue in u:
        # (rows + ue * de) + un * dn, as the sum is written: the same samples, in place.
        r_e, c_e = rows + ue * jac[0][0], cols + ue * jac[1][0]
        for un in u:
            np.rint(r_e + un * jac[0][1], out=r)
            np.rint(c_e + un * jac[1][1], out=c)
            np.greater_equal(r, 0, out=ok)
            ok &= r < ny_px
            np.greater_equal(c, 0, out=ok_c)
            ok &= ok_c
            ok &= c < nx_px
            np.clip(r, 0, ny_px - 1, out=r)
            np.clip(c, 0, nx_px - 1, out=c)
            np.multiply(r.astype(np.int64), nx_px, out=idx)
            idx += c.astype(np.int64)
            np.take(flat, idx, out=v)
            np.maximum(out, v, out=out, where=ok)
    return out


def test_the_compiled_dem_peaks_are_numpys_bit_for_bit():
    """``dem_peaks.cell_peaks``' lattice runs compiled; its numpy reference gives the same
    highest pixels, off the DEM (-inf) and on NaN pixels included."""
    rng = np.random.default_rng(5)
    for ny_px, nx_px, ny, nx in ((40, 50, 9, 11), (17, 13, 30, 25)):
        z = rng.normal(100.0, 40.0, (ny_px, nx_px))
        z[rng.random(z.shape) < 0.02] = np.nan
        theta = rng.uniform(0, np.pi)
        scale = rng.uniform(0.3, 3.0)
        e, n = np.meshgrid(np.arange(nx) - nx / 2, np.arange(ny) - ny / 2)
        rows = ny_px / 2 + scale * (np.sin(theta) * e + np.cos(theta) * n) + rng.normal(0, 0.01, e.shape)
        cols = nx_px + scale * (np.cos(theta) * e - np.sin(theta) * n)  # the east half off the DEM
        jac = [(np.gradient(a, axis=1), np.gradient(a, axis=0)) for a in (rows, cols)]
        u = np.linspace(-0.5, 0.5, 7)
        ref = _cell_peaks_numpy(z, rows, cols, jac, u)
        out = np.empty((ny, nx))
        _compiled.kernels().cell_peaks_lattice(z, rows, cols, *(a for pair in jac for a in pair), u, out)
        assert np.array_equal(out, ref, equal_nan=True)
        assert np.isneginf(ref).any() and np.isnan(ref).any() and np.isfinite(ref).any()


def test_modules_loaded_lazily_are_the_real_modules_on_first_use():
    """``uavmission/_lazy.py``: planning leaves scipy's ``pydoc`` unloaded (a placeholder); an
    ``import`` binds the placeholder, and the first use, however it comes (an attribute, ``from
    ... import``, a module bound before), gets the real module, which is then the one in
    ``sys.modules`` and in its package."""
    code = (
        "import sys, json\n"
        "from uavmission.scenario import load_scenario, resolve\n"
        "from uavmission.planner.run import plan\n"
        f"plan(resolve(load_scenario({str(ROOT / 'missions' / 'paper-case1.toml')!r})), generations=2)\n"
        "print(type(sys.modules['pydoc']).__name__)\n"
        "import pydoc\n"
        "print(pydoc.getdoc(len).split()[0], type(sys.modules['pydoc']).__name__)\n"
        "from uavmission._lazy import lazily\n"
        "lazily('json.tool')\n"
        "import json.tool as early\n"
        "from json.tool import main\n"
        "print(type(early).__name__, early.main is main, json.tool is sys.modules['json.tool'],\n"
        "      type(json.tool).__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.split() == ["_Placeholder", "Return", "module", "_Placeholder", "True", "True", "module"]
