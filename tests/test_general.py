"""The general benchmark in small (issue 17, item 4): generated instances and their certificates.

* every certificate of a generated solvable instance passes the independent checker, and a
  corrupted one fails it (the checker can fail: terrain, geometry, speeds, arrival, separation);
* the planted-infeasible instances carry their proof data (the arrival windows really miss);
* (slow) the planner's plans of the solvable instances pass the independent checker, and the
  planted-infeasible instances exit 1.

The instances are generated here from a fixed seed (``tools/gen_scenarios.py``), with the DEMs of
``../shared/data/dem`` (a skip without them, a failure under ``CI=true``).
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, find_shared_data

sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "tests"))

import independent_check as ic  # noqa: E402

# One worker makes the set (in pytest's cache directory) and plans it: no two writers race.
pytestmark = pytest.mark.xdist_group("general-set")

SEED = 17
SOLVABLE_KINDS = ["syn", "lisbon", "syn", "ok03", "syn", "vestfold", "syn", "ok24", "syn", "lisbon", "syn", "vestfold"]
INFEASIBLE_KINDS = ["inf-window", "inf-enclosed", "inf-terminal", "inf-window", "inf-enclosed", "inf-terminal"]
PLAN_TIMEOUT_S = 60
DEMS_USED = ("LisbonElevation.tif", "OK03.tif", "OK24.tif", "vestfold.tif")


@pytest.fixture(scope="session")
def general_set(request) -> list[dict]:
    """The set, generated once per version of the generator and the checker (kept in pytest's cache
    directory, keyed by their source): the same seed gives the same files, so a cached set is the set."""
    for name in DEMS_USED:
        find_shared_data("dem", name)
    import hashlib

    import gen_scenarios as gen

    h = hashlib.sha256()
    for f in (ROOT / "tools" / "gen_scenarios.py", ROOT / "tests" / "independent_check.py"):
        h.update(f.read_bytes())
    h.update(repr((SEED, SOLVABLE_KINDS, INFEASIBLE_KINDS, str(gen.DEM_DIR))).encode())
    cache = getattr(request.config, "cache", None)  # absent under -p no:cacheprovider
    name = f"general-set-{h.hexdigest()[:16]}"
    out = Path(cache.mkdir(name)) if cache is not None else request.getfixturevalue("tmp_path_factory").mktemp(name)
    index = out / "index.json"
    if index.is_file():
        recs = json.loads(index.read_text())
        if all(Path(r["scenario"]).is_file() and Path(r["cert"]).is_file() for r in recs):
            return recs
    return gen.generate(out, len(SOLVABLE_KINDS) + len(INFEASIBLE_KINDS), SEED, SOLVABLE_KINDS + INFEASIBLE_KINDS,
                        jobs=2, small=True)


def _solvable(general_set):
    return [r for r in general_set if r["solvable"]]


def _cert(rec) -> dict:
    return json.loads(Path(rec["cert"]).read_text())


def test_the_set_is_what_it_claims(general_set):
    sol = _solvable(general_set)
    assert len(sol) == len(SOLVABLE_KINDS)
    assert {r["cause"] for r in general_set if not r["solvable"]} == {"terminal", "arrival_window", "enclosed"}
    # scenario files load in the project's own loader too (they are valid input)
    from uavmission.scenario import load_scenario, resolve

    for r in general_set:
        resolve(load_scenario(r["scenario"]))


def test_every_certificate_passes_the_checker(general_set):
    for r in _solvable(general_set):
        res = ic.check_certificate(r["scenario"], r["cert"])
        assert res.ok, f"{r['name']}: {res.summary()}"
        assert res.min_separation_m >= res.d_safe_m - ic.SEP_TOL_M
        assert res.arrival_spread_s <= 1e-3


def test_the_same_seed_gives_the_same_files(general_set, tmp_path):
    import gen_scenarios as gen

    r = gen.generate(tmp_path, 1, SEED, [general_set[0]["kind"]], small=True)[0]
    assert Path(r["scenario"]).read_text() == Path(general_set[0]["scenario"]).read_text()
    assert json.loads(Path(r["cert"]).read_text())["uavs"] == _cert(general_set[0])["uavs"]


def _check(rec, cert) -> set[str]:
    return {v.kind for v in ic.check_certificate(rec["scenario"], cert).violations}


def test_a_corrupted_certificate_fails(general_set):
    """The checker must be able to fail: each corruption is caught, and by the right check."""
    rec = next(r for r in _solvable(general_set) if r["n_uav"] >= 2)
    good = _cert(rec)
    scn = ic.load_scenario(rec["scenario"])
    raster_land = _land_point(scn)

    c = copy.deepcopy(good)  # a free waypoint moved onto land
    c["uavs"][0]["waypoints"][0] = list(raster_land)
    assert "terrain" in _check(rec, c)

    c = copy.deepcopy(good)  # a speed above the UAV's limit
    c["uavs"][0]["speeds_m_s"][1] = scn.uavs[0].vmax + 5.0
    assert "speed" in _check(rec, c)

    c = copy.deepcopy(good)  # one UAV slower: it arrives late
    u = c["uavs"][-1]
    u["speeds_m_s"] = [u["speeds_m_s"][0]] + [max(scn.uavs[-1].vmin, s * 0.9) for s in u["speeds_m_s"][1:-1]] + [u["speeds_m_s"][-1]]
    u.pop("times_s", None)
    u.pop("arrival_s", None)
    assert "arrival" in _check(rec, c)

    c = copy.deepcopy(good)  # a segment stretched beyond seg_length_m
    w = np.array(c["uavs"][0]["waypoints"])
    s = np.array(c["uavs"][0]["start"])
    d = w[0] - s
    w[0] = s + d / np.hypot(*d) * (scn.seg_len[1] * 1.5)
    c["uavs"][0]["waypoints"] = w.tolist()
    assert "geometry" in _check(rec, c)

    c = copy.deepcopy(good)  # two UAVs flying the same path: far below d_safe
    c["uavs"][1] = {**copy.deepcopy(c["uavs"][0]), "name": c["uavs"][1]["name"]}
    assert "separation" in _check(rec, c)


def _land_point(scn) -> tuple[float, float]:
    """A point of the map where the raw terrain is an obstacle."""
    raw = ic.raw_terrain(scn)
    w, s, e, n = raw.extent
    g = np.linspace(0.02, 0.98, 120)
    E, N = np.meshgrid(w + (e - w) * g, s + (n - s) * g)
    z = raw.elevation(E.ravel(), N.ravel())
    i = int(np.argmax(z))
    assert z[i] >= scn.alt_m - scn.vclear, "no land on this map"
    return float(E.ravel()[i]), float(N.ravel()[i])


def test_planted_arrival_windows_really_miss(general_set):
    """The proof of an arrival-window instance, recomputed from the scenario alone."""
    for r in general_set:
        if r.get("cause") != "arrival_window":
            continue
        scn = ic.load_scenario(r["scenario"])
        raw = ic.raw_terrain(scn)
        w, s, e, n = raw.extent
        far = max(math.hypot(x - scn.target[0], y - scn.target[1]) for x in (w, e) for y in (s, n))
        lo, hi = [], []
        for u in scn.uavs:
            D = float(np.hypot(*(u.start - scn.target)))
            lo.append(D / u.vmax)
            hi.append(min(D + 2 * scn.K * scn.seg_len[1], scn.K * scn.seg_len[1] + far) / u.vmin)
        assert max(lo) > min(hi) + scn.tol_s, r["name"]


def test_planted_terminal_proofs(general_set):
    for r in general_set:
        if r.get("cause") == "terminal":
            d = _cert(r)["detail"]
            assert d["proved"] and d["cells"] > 0 and d["n_uav"] == r["n_uav"]


# --------------------------------------------------------------------------
# The planner on the set (slow with today's planner; the constructive planner should make it quick)


def _plan(rec, tmp_path) -> tuple[int | None, str, Path]:
    out = tmp_path / rec["name"]
    try:
        p = subprocess.run(["uavmission", "plan", rec["scenario"], "-o", str(out), "--json", "--no-images", "-q"],
                           capture_output=True, text=True, timeout=PLAN_TIMEOUT_S)
        return p.returncode, p.stderr, out
    except subprocess.TimeoutExpired:
        return None, "timeout", out


@pytest.mark.slow
@pytest.mark.parametrize("i", range(len(SOLVABLE_KINDS)))
def test_planner_solves_certified_instances(general_set, tmp_path, i):
    rec = _solvable(general_set)[i]
    rc, err, out = _plan(rec, tmp_path)
    assert rc == 0, f"{rec['name']} ({rec['scenario']}) is certified solvable; plan exited {rc}: {err[-800:]}"
    res = ic.check_plan_dir(rec["scenario"], out)
    assert res.ok, f"{rec['name']}: {res.summary()}"


@pytest.mark.slow
@pytest.mark.parametrize("i", range(len(INFEASIBLE_KINDS)))
def test_planner_refuses_planted_infeasible(general_set, tmp_path, i):
    rec = [r for r in general_set if not r["solvable"]][i]
    rc, err, _ = _plan(rec, tmp_path)
    assert rc == 1, f"{rec['name']} is infeasible ({rec['cause']}); plan exited {rc}"
