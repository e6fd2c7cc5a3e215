"""``uavmission plan``: what a user relies on (real runs, no mocks).

Bad input → exit code 2, one readable message on stderr naming the file, the
key, the value and what is allowed, no traceback and no output directory.
A good run → exit code 0, a JSON summary on stdout and a complete output
directory (plan.json, timeline.csv, map.png, convergence.png) that is
replaced atomically and is reproducible from the seed.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import assert_exit
from conftest import MISSIONS
from click.testing import CliRunner, Result

from uavmission.cli.main import cli
from uavmission.terrain import build_terrain
from uavmission.scenario import load_scenario, resolve

PLAN_FILES = {"plan.json", "timeline.csv", "map.png", "convergence.png", "profile.png", "mission.geojson",
              *(f"uav{i}.{ext}" for i in (1, 2, 3) for ext in ("plan", "waypoints"))}
TIMELINE_HEADER = "t_s,uav,east_m,north_m,lat_deg,lon_deg,alt_m,speed_m_s"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

# On the big western island of paper-case1's synthetic terrain (checked below).
ISLAND = (-4000.0, -500.0)
UAV1_START = "start = { east_m = -4583.0, north_m = 2917.0 }"
TARGET = "[target]\neast_m = -1083.0\nnorth_m = 1917.0"


def invoke(*args: str | Path) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def staging_dirs(parent: Path) -> list[Path]:
    return sorted(parent.glob(".*.tmp"))


def assert_input_error(result: Result, tmp_path: Path, *fragments: str) -> str:
    """Exit code 2, every fragment in the message, no traceback, no outputs."""
    err = result.stderr
    assert result.exit_code == 2, (result.exit_code, result.output)
    # The CLI exited on purpose: no exception escaped to Click's runner.
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in err
    assert result.stdout == ""
    for frag in fragments:
        assert frag in err, f"{frag!r} not in stderr:\n{err}"
    assert not (tmp_path / "out").exists()
    assert staging_dirs(tmp_path) == []
    return err


def line_with(text: str, needle: str) -> str:
    lines = [ln for ln in text.splitlines() if needle in ln]
    assert lines, f"no line of stderr mentions {needle!r}:\n{text}"
    return lines[0]


def read_json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


# --------------------------------------------------------------------------
# Bad input: exit code 2, a message, nothing written


def test_missing_scenario_file(tmp_path):
    missing = tmp_path / "no-such.toml"
    r = invoke("plan", missing, "-o", tmp_path / "out")
    assert_input_error(r, tmp_path, str(missing), "no such scenario file")


def test_toml_syntax_error_names_the_line(tmp_path, write_scenario, case1_text):
    lineno = case1_text.splitlines().index("w1 = 1.0") + 1
    path = write_scenario("syntax.toml", ("w1 = 1.0", "w1 = = 1.0"))
    r = invoke("plan", path, "-o", tmp_path / "out")
    err = assert_input_error(r, tmp_path, str(path), "TOML syntax error")
    assert re.search(rf"\bline {lineno}\b", err), err


def test_unknown_key_in_uav_table_lists_allowed_keys(tmp_path, write_scenario):
    path = write_scenario("unknown.toml", ("speed_min_m_s = 12.0", "speed_mn_m_s = 12.0"))
    r = invoke("plan", path, "-o", tmp_path / "out")
    err = assert_input_error(r, tmp_path, str(path), "uav[0]", "speed_mn_m_s")
    line = line_with(err, "speed_mn_m_s")
    assert "uav[0]" in line and "unknown key" in line
    assert "allowed keys" in line
    for key in ("speed_min_m_s", "speed_max_m_s", "speed_initial_m_s", "start", "sysid", "name"):
        assert key in line, line


def test_unknown_top_level_table_lists_allowed_keys(tmp_path, write_scenario):
    path = write_scenario("toplevel.toml", ("[coordination]", "[cordination]"))
    r = invoke("plan", path, "-o", tmp_path / "out")
    err = assert_input_error(r, tmp_path, str(path), "cordination")
    line = line_with(err, "'cordination'")
    assert "unknown key" in line and "allowed keys" in line
    for key in ("coordination", "terrain", "uav", "de", "path"):
        assert re.search(rf"\b{key}\b", line.split("allowed keys")[1]), line


def test_island_point_is_an_obstacle(write_scenario):
    """The fixture point really is on an island (else the next two tests test nothing)."""
    sc = resolve(load_scenario(write_scenario("case1.toml")))
    terrain = build_terrain(sc)
    r, c = terrain.cell_index(*ISLAND)
    floor = sc.doc.flight.alt_m - sc.doc.flight.vertical_clearance_m
    assert bool(terrain.contains(*ISLAND))
    assert terrain.elevation_m[r, c] >= floor


def test_start_inside_an_obstacle(tmp_path, write_scenario):
    path = write_scenario("start-island.toml",
                          (UAV1_START, "start = { east_m = -4000.0, north_m = -500.0 }"))
    r = invoke("plan", path, "-o", tmp_path / "out", "--generations", "5")
    err = assert_input_error(r, tmp_path, str(path), "uav[0]", "start", "obstacle")
    line = line_with(err, "obstacle")
    assert "-4000.0" in line and "-500.0" in line
    assert "open water" in line  # what is allowed


def test_target_inside_an_obstacle(tmp_path, write_scenario):
    path = write_scenario("target-island.toml", (TARGET, "[target]\neast_m = -4000.0\nnorth_m = -500.0"))
    r = invoke("plan", path, "-o", tmp_path / "out", "--generations", "5")
    err = assert_input_error(r, tmp_path, str(path), "target", "obstacle")
    line = line_with(err, "obstacle")
    assert "target" in line and "-4000.0" in line and "-500.0" in line
    assert "open water" in line


def test_target_outside_the_terrain(tmp_path, write_scenario):
    path = write_scenario("target-off.toml", (TARGET, "[target]\neast_m = 20000.0\nnorth_m = 1917.0"))
    r = invoke("plan", path, "-o", tmp_path / "out", "--generations", "5")
    err = assert_input_error(r, tmp_path, str(path), "target", "20000.0", "outside the terrain")
    assert "-5000..5000" in line_with(err, "20000.0")  # the terrain's extent


def test_min_speed_above_max_speed(tmp_path, write_scenario):
    path = write_scenario("speeds.toml", ("speed_min_m_s = 12.0", "speed_min_m_s = 22.0"))
    r = invoke("plan", path, "-o", tmp_path / "out")
    err = assert_input_error(r, tmp_path, str(path), "uav[0]", "speed_min_m_s = 22.0", "speed_max_m_s = 20.0")
    assert "speed_min_m_s <= speed_max_m_s" in line_with(err, "speed_min_m_s = 22.0")


def test_initial_speed_outside_the_speed_range(tmp_path, write_scenario):
    path = write_scenario("initial.toml", ("speed_initial_m_s = 17.0", "speed_initial_m_s = 25.0"))
    r = invoke("plan", path, "-o", tmp_path / "out")
    err = assert_input_error(r, tmp_path, str(path), "uav[1]", "speed_initial_m_s = 25.0")
    assert "[12.0, 20.0]" in line_with(err, "speed_initial_m_s = 25.0")


def test_empty_bounds_interval(tmp_path, write_scenario):
    path = write_scenario("interval.toml", ("seg_length_m = [400.0, 3500.0]", "seg_length_m = [3000.0, 500.0]"))
    r = invoke("plan", path, "-o", tmp_path / "out")
    err = assert_input_error(r, tmp_path, str(path), "path.seg_length_m", "3000.0", "500.0")
    assert "low <= high" in line_with(err, "seg_length_m")


def test_duplicate_sysid(tmp_path, write_scenario):
    path = write_scenario("sysid.toml", ("sysid = 2", "sysid = 1"))
    r = invoke("plan", path, "-o", tmp_path / "out")
    err = assert_input_error(r, tmp_path, str(path), "uav[1].sysid = 1", "uav[0]")
    assert "own sysid" in line_with(err, "uav[1].sysid")


def test_geotiff_without_crs(tmp_path, write_scenario, case1_text):
    rasterio = pytest.importorskip("rasterio")
    from rasterio import Affine

    tif = tmp_path / "no-crs.tif"
    with rasterio.open(tif, "w", driver="GTiff", width=16, height=16, count=1, dtype="float32",
                       transform=Affine(100.0, 0.0, 0.0, 0.0, -100.0, 1600.0)) as ds:
        ds.write(np.zeros((16, 16), np.float32), 1)
    with rasterio.open(tif) as ds:
        assert ds.crs is None
    start, end = case1_text.index("[terrain]"), case1_text.index("[flight]")
    text = case1_text[:start] + f'[terrain]\nsource = "geotiff"\npath = "{tif}"\n\n' + case1_text[end:]
    path = write_scenario("geotiff.toml", text=text)
    r = invoke("plan", path, "-o", tmp_path / "out", "--generations", "5")
    err = assert_input_error(r, tmp_path, str(path), "terrain.path", str(tif), "no CRS")
    assert "EPSG" in line_with(err, "no CRS")  # what a DEM needs


def test_population_below_minimum_is_a_usage_error(tmp_path):
    r = invoke("plan", "--population", "2", "-o", tmp_path / "out")
    assert_input_error(r, tmp_path, "--population", "2", "x>=4")


def test_real_executable_bad_input_has_no_traceback(tmp_path, write_scenario):
    path = write_scenario("start-island.toml",
                          (UAV1_START, "start = { east_m = -4000.0, north_m = -500.0 }"))
    exe = shutil.which("uavmission")
    cmd = [exe] if exe else [sys.executable, "-m", "uavmission.cli.main"]
    env = {k: v for k, v in os.environ.items() if k != "UAVMISSION_DEBUG"}
    proc = subprocess.run([*cmd, "plan", str(path), "-o", str(tmp_path / "out"), "--generations", "5"],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
    assert "uavmission: error:" in proc.stderr
    assert str(path) in proc.stderr and "uav[0]" in proc.stderr and "obstacle" in proc.stderr
    assert not (tmp_path / "out").exists()
    assert staging_dirs(tmp_path) == []


def test_the_console_script_ends_a_plan_with_every_file_and_its_whole_output(tmp_path, case1_text, write_scenario):
    """After a plan the console script ends the process without the interpreter's teardown
    (main.main): the JSON on a pipe is complete, every file and image is there, the image worker
    is gone, and the exit code is the plan's; an infeasible plan still exits 1."""
    src = tmp_path / "case1.toml"
    src.write_text(case1_text, encoding="utf-8")
    cmd = [sys.executable, "-m", "uavmission.cli.main", "plan", str(src), "-o", str(tmp_path / "out"), "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["coordinated"] and doc["output"] == str(tmp_path / "out")
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"plan.json", "timeline.csv", "map.png", "convergence.png", "profile.png", "mission.geojson"} <= names
    assert staging_dirs(tmp_path) == []
    # No common arrival (test_a_scenario_without_a_common_arrival_exits_1_naming_the_uavs): exit 1.
    apart = write_scenario(
        "apart.toml",
        ("seg_length_m = [400.0, 3500.0]", "seg_length_m = [400.0, 500.0]"),
        ("start = { east_m = 3333.0, north_m = 2917.0 }", "start = { east_m = 4500.0, north_m = -4500.0 }"),
        ("start = { east_m = 417.0, north_m = -1667.0 }", "start = { east_m = -1083.0, north_m = 817.0 }"),
    )
    proc = subprocess.run([*cmd[:4], str(apart), "-o", str(tmp_path / "apart"), "--generations", "20", "-q"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "no common arrival exists on these paths" in proc.stderr and "Traceback" not in proc.stderr


# --------------------------------------------------------------------------
# A successful run

GENERATIONS = 40  # enough for a coordinated plan of case 1 (seed 3)


@pytest.fixture(scope="module")
def case1_run(tmp_path_factory, case1_text):
    """``plan paper-case1 -o OUT --generations 20 --seed 3 --json``, once per module."""
    base = tmp_path_factory.mktemp("run")
    src = base / "paper-case1.toml"
    src.write_text(case1_text, encoding="utf-8")
    out = base / "out"
    r = invoke("plan", src, "-o", out, "--generations", GENERATIONS, "--seed", "3", "--json")
    return src, out, r


def test_run_exits_0_and_prints_a_json_summary(case1_run):
    src, out, r = case1_run
    assert r.exit_code == 0, r.output
    assert "Traceback" not in r.stderr
    s = json.loads(r.stdout)  # stdout is only the JSON (progress goes to stderr)
    for key in ("feasible", "cost", "terms", "arrival_spread_pct", "min_separation_m",
                "generations_to_feasible", "evaluations", "optimizer_s", "kernel_load_s", "seed", "uavs"):
        assert key in s, key
    assert s["feasible"] is True
    assert s["seed"] == 3
    assert set(s["terms"]) == {"f1", "f2", "f3", "f4", "f5"}
    assert all(isinstance(v, float) for v in s["terms"].values())
    assert isinstance(s["cost"], float) and np.isfinite(s["cost"])
    assert 0.0 <= s["arrival_spread_pct"] < 100.0
    assert s["min_separation_m"] >= 1250.0  # feasible: d_safe is kept
    assert isinstance(s["generations_to_feasible"], int) and 0 <= s["generations_to_feasible"] <= GENERATIONS
    # The refinement of a constructed plan may stop before the budget once it stops improving.
    assert 1 <= s["generations"] <= GENERATIONS and s["evaluations"] == 50 * (s["generations"] + 1)
    assert 0.0 <= s["kernel_load_s"] <= s["optimizer_s"] + 1e-3  # counted inside optimizer_s
    assert [(u["name"], u["sysid"]) for u in s["uavs"]] == [("uav1", 1), ("uav2", 2), ("uav3", 3)]
    for u in s["uavs"]:
        assert u["arrival_s"] > 0 and u["length_m"] > 0
    assert set(p.name for p in out.iterdir()) == PLAN_FILES
    assert staging_dirs(out.parent) == []


def test_plan_json(case1_run):
    src, out, r = case1_run
    d = read_json(out / "plan.json")
    s = json.loads(r.stdout)
    assert d["scenario"]["name"] == "paper-case1"
    assert d["scenario"]["file"] == str(src)
    assert d["frame"]["origin"] == {"lat_deg": 37.20, "lon_deg": 25.60, "alt_m": 0.0}
    t = d["target"]
    assert (t["east_m"], t["north_m"]) == (-1083.0, 1917.0)
    # ~1.9 km north and ~1.1 km west of the origin
    assert 37.20 < t["lat_deg"] < 37.25 and 25.55 < t["lon_deg"] < 25.60
    assert d["d_safe_m"] == 1250.0
    starts = {"uav1": (-4583.0, 2917.0), "uav2": (3333.0, 2917.0), "uav3": (417.0, -1667.0)}
    assert [(u["name"], u["sysid"]) for u in d["uavs"]] == [("uav1", 1), ("uav2", 2), ("uav3", 3)]
    for u, su in zip(d["uavs"], s["uavs"]):
        wps = u["waypoints"]
        assert len(wps) == 3 + 2  # start, free_waypoints = 3, target
        for wp in wps:
            for key in ("east_m", "north_m", "lat_deg", "lon_deg", "alt_m", "speed_m_s", "t_s"):
                assert isinstance(wp[key], (int, float)), (u["name"], key, wp)
            assert wp["alt_m"] == 60.0
            assert 12.0 - 1e-9 <= wp["speed_m_s"] <= 20.0 + 1e-9
        assert (wps[0]["east_m"], wps[0]["north_m"]) == starts[u["name"]]
        assert (wps[-1]["east_m"], wps[-1]["north_m"]) == (-1083.0, 1917.0)
        assert (wps[-1]["lat_deg"], wps[-1]["lon_deg"]) == (t["lat_deg"], t["lon_deg"])
        ts = [wp["t_s"] for wp in wps]
        assert ts[0] == 0.0 and all(b > a for a, b in zip(ts, ts[1:]))
        assert ts[-1] == pytest.approx(su["arrival_s"], abs=1e-3)
    conv = d["convergence"]
    assert len(conv["best"]) == len(conv["worst"]) == d["summary"]["generations"] + 1 <= GENERATIONS + 1
    assert all(b <= w for b, w in zip(conv["best"], conv["worst"]))
    assert all(b2 <= b1 for b1, b2 in zip(conv["best"], conv["best"][1:]))  # elitist DE
    assert d["summary"]["cost"] == s["cost"]


def test_timeline_csv(case1_run):
    _, out, r = case1_run
    text = (out / "timeline.csv").read_text(encoding="utf-8")
    assert text.splitlines()[0] == TIMELINE_HEADER
    rows = list(csv.DictReader(io.StringIO(text)))
    arrival = {u["name"]: u["arrival_s"] for u in json.loads(r.stdout)["uavs"]}
    assert {row["uav"] for row in rows} == set(arrival)
    for name, t_arr in arrival.items():
        mine = [row for row in rows if row["uav"] == name]
        ts = [float(row["t_s"]) for row in mine]
        assert len(ts) > 10
        assert ts[0] == 0.0
        assert all(b > a for a, b in zip(ts, ts[1:])), name
        assert ts[-1] == pytest.approx(t_arr, abs=2e-3)
        last = mine[-1]
        assert (float(last["east_m"]), float(last["north_m"])) == pytest.approx((-1083.0, 1917.0), abs=1e-2)
        for row in mine:
            assert float(row["alt_m"]) == 60.0
            assert 12.0 - 1e-3 <= float(row["speed_m_s"]) <= 20.0 + 1e-3
            assert 37.1 < float(row["lat_deg"]) < 37.3 and 25.5 < float(row["lon_deg"]) < 25.7


@pytest.mark.parametrize("name", ["map.png", "convergence.png", "profile.png"])
def test_images_are_valid_pngs(case1_run, name):
    from PIL import Image

    _, out, _ = case1_run
    path = out / name
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        w, h = im.size
        assert im.format == "PNG"
        assert 200 <= w <= 5000 and 200 <= h <= 5000
        px = np.asarray(im.convert("RGB"))
    assert px.std() > 1.0  # not a blank canvas


# --------------------------------------------------------------------------
# Re-running, the default scenario, reproducibility


def test_rerun_replaces_files_and_keeps_user_files(tmp_path, write_scenario):
    # The paper's DE, whose plans differ from seed to seed after 5 generations.
    src = write_scenario("case1.toml", ("seed = 0", 'seed = 0\nalgorithm = "paper"'))
    out = tmp_path / "out"
    r1 = invoke("plan", src, "-o", out, "--generations", "5", "--seed", "3", "-q")
    assert r1.exit_code in (0, 1), r1.output
    first_plan = (out / "plan.json").read_text(encoding="utf-8")
    first_timeline = (out / "timeline.csv").read_text(encoding="utf-8")
    notes = out / "notes.txt"
    notes.write_text("mine\n", encoding="utf-8")

    r2 = invoke("plan", src, "-o", out, "--generations", "5", "--seed", "4", "-q")
    assert r2.exit_code in (0, 1), r2.output
    assert "Traceback" not in r2.stderr
    second = read_json(out / "plan.json")
    assert (out / "plan.json").read_text(encoding="utf-8") != first_plan
    assert second["summary"]["seed"] == 4
    assert second["design_vector"] != json.loads(first_plan)["design_vector"]
    assert (out / "timeline.csv").read_text(encoding="utf-8") != first_timeline
    assert notes.read_text(encoding="utf-8") == "mine\n"
    assert {p.name for p in out.iterdir()} == PLAN_FILES | {"notes.txt"}
    assert staging_dirs(tmp_path) == []
    assert staging_dirs(out) == []


def test_default_scenario_writes_out_paper_case1(tmp_path):
    runner = CliRunner()
    with runner.isolated_filesystem(temp_dir=tmp_path) as cwd:
        r = runner.invoke(cli, ["plan", "--generations", "3", "-q"])
        assert "Traceback" not in r.stderr
        plan_json = Path(cwd) / "out" / "paper-case1" / "plan.json"
        assert plan_json.is_file(), r.output
        d = read_json(plan_json)
        # exit code 1 only for a plan that is not coordinated, and then the outputs are still written
        assert r.exit_code == (0 if d["summary"]["coordinated"] else 1), r.output
        if r.exit_code == 1:
            assert "the plan is not coordinated" in r.stderr
            for problem in d["summary"]["problems"]:
                assert problem in r.stderr
        assert d["scenario"]["name"] == "paper-case1"
        assert d["scenario"]["file"] is None
        assert len(d["convergence"]["best"]) == 3 + 1
        assert {p.name for p in (Path(cwd) / "out" / "paper-case1").iterdir()} == PLAN_FILES
        assert os.listdir(cwd) == ["out"]
        assert os.listdir(Path(cwd) / "out") == ["paper-case1"]  # no staging dir left


def test_same_seed_gives_the_same_plan(tmp_path, write_scenario):
    src = write_scenario("case1.toml")
    docs, timelines = [], []
    for name in ("a", "b"):
        r = invoke("plan", src, "-o", tmp_path / name, "--generations", "5", "--seed", "11", "-q")
        assert r.exit_code in (0, 1), r.output
        docs.append(read_json(tmp_path / name / "plan.json"))
        timelines.append((tmp_path / name / "timeline.csv").read_bytes())
    a, b = docs
    assert a["uavs"] == b["uavs"]
    assert a["design_vector"] == b["design_vector"]
    assert a["convergence"] == b["convergence"]
    assert timelines[0] == timelines[1]
    for d in docs:
        d["summary"].pop("optimizer_s")  # wall times
        d["summary"].pop("kernel_load_s")
    assert a == b


def test_speeds_outside_the_profile_are_refused_before_planning(tmp_path, write_scenario, case1_text, monkeypatch):
    src = write_scenario("mc.toml", text=case1_text + '\n[mission]\nprofile = "px4-multicopter"\n')
    out = tmp_path / "out"
    r = invoke("plan", write_scenario("ok.toml"), "-o", out, "--generations", "20", "-q")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    import uavmission.planner.de as de_module
    import uavmission.planner.run as run_module

    def no_planning(*a, **k):
        raise AssertionError("the planner ran before the speeds were checked")

    with monkeypatch.context() as m:  # not one optimiser generation, not the planner at all
        m.setattr(run_module, "plan", no_planning)
        m.setattr(de_module.DifferentialEvolution, "step", no_planning)
        r = invoke("plan", src, "-o", out, "--generations", "20", "-q")
    assert_exit(r, 2)
    # Up front, naming the UAV, the key and the firmware's limit; the earlier plan is untouched.
    assert "uav[0] ('uav1').speed_max_m_s" in r.stderr and "MPC_XY_VEL_MAX = 12 m/s" in r.stderr
    assert "--fit-profile" in r.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # Asked to, it plans within the vehicle's limits and the missions are written.
    r = invoke("plan", src, "-o", out, "--generations", "20", "--fit-profile", "--json")
    assert r.exit_code in (0, 1), r.output
    doc = read_json(out / "plan.json")
    assert max(w["speed_m_s"] for u in doc["uavs"] for w in u["waypoints"]) <= 12.0 + 1e-6
    assert doc["missions"] is not None


def test_an_export_for_a_slower_vehicle_keeps_the_plan_and_exits_2(tmp_path, write_scenario):
    out = tmp_path / "out"
    assert invoke("plan", write_scenario("ok.toml"), "-o", out, "--generations", "20", "-q").exit_code == 0
    r = invoke("export", out, "--vehicle", "px4-multicopter", "-q")
    assert_exit(r, 2)
    assert "MPC_XY_VEL_MAX = 12 m/s" in r.stderr
    assert (out / "plan.json").is_file()


def test_unfinished_plan_names_each_uav_and_constraint(tmp_path, write_scenario):
    """Three generations of the paper's DE are not enough: exit 1, and every
    failure names the UAV and what it breaks (a leg and where, a pair and
    when, an arrival)."""
    out = tmp_path / "p"
    src = write_scenario("paper.toml", ("seed = 0", 'seed = 0\nalgorithm = "paper"'))
    r = invoke("plan", src, "--generations", "3", "-o", out, "-q")
    assert r.exit_code == 1, r.output
    problems = read_json(out / "plan.json")["summary"]["problems"]
    assert problems
    shown = [p for p in problems if f"paper-case1: {p}" in r.stderr]
    # At most three of each kind on stderr (worst first), the rest counted; all of them in plan.json.
    assert len(shown) >= min(len(problems), 3)
    if len(shown) < len(problems):
        assert "(all of them: plan.json, summary.problems)" in r.stderr
    for problem in problems:
        assert re.match(r"uav\d (leg \d \(waypoint \d -> \d\) .* at E-?\d+ N-?\d+ m \(|and uav\d are \d+ m apart "
                        r"at t = \d+ s|arrives at )", problem), problem


def test_a_scenario_without_a_common_arrival_exits_1_naming_the_uavs(write_scenario, tmp_path):
    """uav3 starts 1.1 km from the target, uav2 8.5 km away: with free
    segments of at most 500 m uav3's path stays under 4.1 km (at most about
    330 s at 12 m/s) and uav2's over 8.5 km (at least 425 s at 20 m/s), so no
    schedule brings them in together."""
    path = write_scenario(
        "apart.toml",
        ("seg_length_m = [400.0, 3500.0]", "seg_length_m = [400.0, 500.0]"),
        ("start = { east_m = 3333.0, north_m = 2917.0 }", "start = { east_m = 4500.0, north_m = -4500.0 }"),
        ("start = { east_m = 417.0, north_m = -1667.0 }", "start = { east_m = -1083.0, north_m = 817.0 }"),
    )
    out = tmp_path / "p"
    r = invoke("plan", path, "--generations", "20", "-o", out, "-q")
    assert r.exit_code == 1, r.output
    assert "no common arrival exists on these paths" in r.stderr
    assert re.search(r"uav\d cannot arrive before \d+\.\d s \(\d+ m at up to 20 m/s\) and uav3 not after", r.stderr), r.stderr
    assert (out / "plan.json").is_file()  # written for inspection


def test_no_images_writes_the_plan_and_missions_without_pngs(tmp_path, write_scenario):
    src = write_scenario("case1.toml")
    out = tmp_path / "out"
    r1 = invoke("plan", src, "-o", out, "--generations", "5", "-q")
    assert {"map.png", "convergence.png", "profile.png"} <= {p.name for p in out.iterdir()}, r1.output
    r2 = invoke("plan", src, "-o", out, "--generations", "5", "-q", "--no-images")
    assert r2.exit_code in (0, 1), r2.output
    # No images, and none left over from the first run (they would show another plan).
    assert {p.name for p in out.iterdir()} == PLAN_FILES - {"map.png", "convergence.png", "profile.png"}


def test_a_point_in_degrees_is_echoed_in_degrees_and_a_swap_is_suggested(tmp_path, write_scenario, case1_text):
    sc = resolve(load_scenario(MISSIONS / "paper-case1.toml"))
    lat, lon = (float(v) for v in sc.frame.horizontal_to_geodetic(*sc.target_m))
    text = case1_text.replace(TARGET, f"[target]\nlat_deg = {lon:.7f}\nlon_deg = {lat:.7f}")
    assert text != case1_text
    r = invoke("plan", write_scenario("swapped.toml", text=text), "-o", tmp_path / "o", "-q")
    assert_exit(r, 2)
    assert f"lat_deg = {lon:.7f}".rstrip("0") in r.stderr and "outside the terrain" in r.stderr
    assert f"with lat and lon swapped (lat_deg = {lat:.7f}".rstrip("0") in r.stderr


def test_a_missing_relative_dem_names_the_directory_it_was_looked_for_in(tmp_path):
    text = (MISSIONS / "islands-geotiff.toml").read_text()
    text = re.sub(r'(?m)^path = .*$', 'path = "dems/nowhere.tif"', text, count=1)
    src = tmp_path / "sub" / "s.toml"
    src.parent.mkdir()
    src.write_text(text)
    r = invoke("plan", src, "-o", tmp_path / "o", "-q")
    assert_exit(r, 2)
    assert "dems/nowhere.tif" in r.stderr and f"directory {src.parent.resolve()}" in r.stderr


def test_a_redirected_stderr_gets_no_progress_bar(tmp_path, write_scenario):
    """stderr to a log file or a pipe (here Click's runner's buffer): no bar and none of its
    carriage-return redraws in it, the summary as on a terminal."""
    r = invoke("plan", write_scenario("ok.toml"), "-o", tmp_path / "o", "--generations", "5")
    assert_exit(r, 0)
    assert "COORDINATED" in r.stdout
    assert "gen/s" not in r.stderr and "\r" not in r.stderr


def test_quiet_hides_the_bar_and_warnings_but_not_the_summary(tmp_path, write_scenario):
    r = invoke("plan", write_scenario("ok.toml"), "-o", tmp_path / "o", "--generations", "5", "-q")
    assert_exit(r, 0)
    assert r.stdout.startswith("scenario ") and "COORDINATED" in r.stdout
    assert "attempt(s)" in r.stdout and "evaluations in" in r.stdout
    assert "gen/s" not in r.stderr and "it/s" not in r.stderr and "WARNING" not in r.stderr
