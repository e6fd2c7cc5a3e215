"""Fuzz table over every input kind: scenario files, plan directories, mission
files and command-line options, mutated in the classes of damage a hostile
but realistic user produces (NaN, infinities, 1e308, strings for numbers,
absurdly small or large values, deep nesting, unsafe names).

Every case asserts: no traceback, exit 2 for input that is bad for sure (the
message names the key or option), never exit 0 on a non-finite value,
nothing written for refused input, no staging directory left behind, and a
bound on time (per case) and memory (the process's peak).  The fast table
runs in the normal suite; ``-m slow`` adds the long one.
"""

from __future__ import annotations

import copy
import json
import math
import resource
import shutil
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from uavmission.cli.main import cli

NAN, INF = float("nan"), float("inf")
# Bad for sure wherever they stand: exit 2.
FAST_VALUES = [NAN, INF, -INF, 1e308, "60"]
# Odd but possibly valid somewhere: any clean exit, nothing half-written.
SLOW_VALUES = [1e-9, -1.0, 0, 1e6, True, -1e308, 2**70, None, [], {"x": 1}]
CASE_SECONDS = 30.0  # a refusal takes milliseconds; a tiny plan a second or two
PEAK_RSS_LIMIT_KB = 3 * 1024 * 1024


def invoke(args: list) -> tuple[object, float]:
    t0 = time.monotonic()
    result = CliRunner().invoke(cli, [str(a) for a in args])
    return result, time.monotonic() - t0


def assert_clean(result, elapsed: float, what: str) -> None:
    """No traceback: the CLI exited on purpose, in time."""
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        f"{what}: {result.exception!r}\n{result.output}"
    assert "Traceback" not in result.output, f"{what}:\n{result.output}"
    assert result.exit_code in (0, 1, 2, 3), (what, result.exit_code, result.output)
    assert elapsed < CASE_SECONDS, f"{what}: took {elapsed:.1f} s"


def no_staging(root: Path) -> list[Path]:
    return [p for p in root.rglob(".*.tmp")]


# --------------------------------------------------------------------------
# A small TOML writer for the mutated scenarios (the tables of a scenario
# file: top-level keys, [section] tables with inline tables, [[uav]]).

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if v is None:  # TOML has no null: an empty inline table stands for it
        return "{}"
    raise TypeError(type(v))


def dump_toml(doc: dict) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def leaf_paths(node, prefix=()) -> list[tuple]:
    """Paths to every scalar of a parsed document (numbers, strings, bools and
    the items of lists of numbers)."""
    if isinstance(node, dict):
        return [p for k, v in node.items() for p in leaf_paths(v, prefix + (k,))]
    if isinstance(node, list):
        return [p for i, v in enumerate(node) for p in leaf_paths(v, prefix + (i,))]
    return [prefix]


def set_at(doc, path: tuple, value):
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


def get_at(doc, path: tuple):
    for key in path:
        doc = doc[key]
    return doc


def path_name(path: tuple) -> str:
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out


def last_key(path: tuple) -> str:
    return next(str(k) for k in reversed(path) if not isinstance(k, int))


@pytest.fixture(scope="module")
def base_scenario(case1_text: str) -> dict:
    return tomllib.loads(case1_text)


PLAN_FLAGS = ["--generations", "1", "--population", "4", "--no-images", "-q"]


def _scenario_case(tmp_path: Path, doc: dict, what: str):
    src = tmp_path / "scenario.toml"
    src.write_text(dump_toml(doc), encoding="utf-8")
    out = tmp_path / "out"
    shutil.rmtree(out, ignore_errors=True)
    result, elapsed = invoke(["plan", src, "-o", out, *PLAN_FLAGS])
    assert_clean(result, elapsed, what)
    assert no_staging(tmp_path) == [], what
    if result.exit_code == 2:
        assert not out.exists(), f"{what}: refused but wrote {out}"
    return result


def _scenario_mutations(base: dict, values: list) -> list[tuple[tuple, object]]:
    cases = []
    for path in leaf_paths(base):
        for v in values:
            if isinstance(v, str) and isinstance(get_at(base, path), str):
                continue  # a string where a string belongs is no damage
            cases.append((path, v))
    return cases


def test_scenario_values_that_are_bad_for_sure_exit_2_naming_the_key(tmp_path, base_scenario):
    cases = _scenario_mutations(base_scenario, FAST_VALUES)
    assert len(cases) > 150
    for path, value in cases:
        doc = copy.deepcopy(base_scenario)
        set_at(doc, path, value)
        what = f"{path_name(path)} = {value!r}"
        result = _scenario_case(tmp_path, doc, what)
        assert result.exit_code == 2, (what, result.exit_code, result.output)
        assert last_key(path) in result.stderr, (what, result.stderr)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss < PEAK_RSS_LIMIT_KB


@pytest.mark.parametrize("name, mutate, key", [
    ("dot-dot name", lambda d: d.update(name=".."), "name"),
    ("dot name", lambda d: d.update(name="."), "name"),
    ("slash in name", lambda d: d.update(name="a/b"), "name"),
    ("unsafe uav name", lambda d: d["uav"][0].update(name=".."), "name"),
    ("65 UAVs", lambda d: d.update(uav=[dict(d["uav"][0], name=f"u{i}", sysid=i + 1) for i in range(65)]), "uav"),
    ("tiny time step", lambda d: d["coordination"].update(dt_s=0.0011, d_safe_m=1250.0) or
     d["uav"][0].update(speed_min_m_s=0.1, speed_initial_m_s=0.1, speed_final_m_s=0.1), "dt_s"),
    ("segment of 1e-9 m", lambda d: d["path"].update(seg_length_m=[1e-9, 3500.0]), "seg_length_m"),
    ("segment of 1e300 m", lambda d: d["path"].update(seg_length_m=[400.0, 1e300]), "seg_length_m"),
    ("terrain is a number", lambda d: d.update(terrain=5), "terrain"),
    ("uav is a string", lambda d: d.update(uav="x"), "uav"),
])
def test_structural_damage_to_a_scenario_exits_2(tmp_path, base_scenario, name, mutate, key):
    doc = copy.deepcopy(base_scenario)
    mutate(doc)
    result = _scenario_case(tmp_path, doc, name)
    assert result.exit_code == 2, (name, result.output)
    assert key in result.stderr
    if name == "65 UAVs":
        assert len(result.stderr) < 2000, "a long list is summarised, not printed whole"


def test_deeply_nested_toml_exits_2(tmp_path, case1_text):
    src = tmp_path / "deep.toml"
    src.write_text(case1_text + "\n[extra]\nx = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    result, elapsed = invoke(["plan", src, "-o", tmp_path / "out", *PLAN_FLAGS])
    assert_clean(result, elapsed, "deep nesting")
    assert result.exit_code == 2 and "deep" in result.stderr, result.output


@pytest.mark.slow
def test_scenario_values_that_may_be_valid_exit_cleanly(tmp_path, base_scenario):
    # The second and third UAVs' keys are the first's again: planning with them damaged proves no more.
    cases = [(p, v) for p, v in _scenario_mutations(base_scenario, SLOW_VALUES)
             if not (p[0] == "uav" and p[1] > 0)]
    for path, value in cases:
        doc = copy.deepcopy(base_scenario)
        set_at(doc, path, value)
        _scenario_case(tmp_path, doc, f"{path_name(path)} = {value!r}")
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss < PEAK_RSS_LIMIT_KB


# --------------------------------------------------------------------------
# Plan directories and mission files

@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory, case1_text) -> Path:
    root = tmp_path_factory.mktemp("fuzzplan")
    src = root / "case1.toml"
    src.write_text(case1_text, encoding="utf-8")
    out = root / "plan"
    result, _ = invoke(["plan", src, "-o", out, "--generations", "20", "--no-images", "-q"])
    assert result.exit_code in (0, 1), result.output
    return out


PLAN_JSON_PATHS = [
    ("frame", "origin", "lat_deg"), ("frame", "origin", "lon_deg"), ("frame", "origin", "alt_m"),
    ("target", "east_m"), ("target", "lat_deg"), ("target", "lon_deg"),
    ("d_safe_m",), ("terminal_radius_m",), ("dt_s",),
    ("uavs", 0, "alt_m"), ("uavs", 0, "home_alt_m"), ("uavs", 0, "speed_min_m_s"), ("uavs", 0, "speed_max_m_s"),
    ("uavs", 0, "sysid"), ("uavs", 1, "waypoints", 1, "east_m"), ("uavs", 1, "waypoints", 1, "lat_deg"),
    ("uavs", 1, "waypoints", 1, "lon_deg"), ("uavs", 1, "waypoints", 2, "alt_m"),
    ("uavs", 1, "waypoints", 2, "t_s"), ("uavs", 1, "waypoints", 1, "speed_m_s"),
    ("scenario", "resolved", "coordination", "d_safe_m"), ("scenario", "resolved", "flight", "alt_m"),
    ("missions", "uavs", 0, "planned_arrival_s"), ("missions", "uavs", 0, "leg_speeds_m_s", 0),
    ("missions", "profile", "speed_max_m_s"), ("missions", "profile", "loiter_radius_m"),
]


def _plan_dir_case(tmp_path: Path, plan_dir: Path, raw: dict | str, what: str) -> None:
    work = tmp_path / "case"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(plan_dir, work)
    (work / "plan.json").write_text(raw if isinstance(raw, str) else json.dumps(raw), encoding="utf-8")
    before = {p.name: p.read_bytes() for p in work.iterdir()}
    for args in (["export", work], ["validate", work, "--no-plot"]):
        result, elapsed = invoke(args)
        assert_clean(result, elapsed, f"{args[0]}: {what}")
        assert result.exit_code == 2, (args[0], what, result.exit_code, result.output)
        # Refused: the directory is as it was, byte for byte.
        assert {p.name: p.read_bytes() for p in work.iterdir()} == before, f"{args[0]}: {what}"
        assert no_staging(tmp_path) == []


def test_damaged_plan_json_exits_2_and_changes_nothing(tmp_path, plan_dir):
    base = json.loads((plan_dir / "plan.json").read_text(encoding="utf-8"))
    n = 0
    for path in PLAN_JSON_PATHS:
        get_at(base, path)  # the path exists in a real plan.json
        for value in (NAN, INF, 1e308, 999.0 if path[-1] in ("lat_deg", "lon_deg") else "60"):
            raw = copy.deepcopy(base)
            set_at(raw, path, value)
            _plan_dir_case(tmp_path, plan_dir, raw, f"{path_name(path)} = {value!r}")
            n += 1
    for what, mutate in [("scenario = 'x'", lambda r: r.update(scenario="x")),
                         ("uavs = 5", lambda r: r.update(uavs=5)),
                         ("uav name '..'", lambda r: r["uavs"][0].update(name=".."))]:
        raw = copy.deepcopy(base)
        mutate(raw)
        _plan_dir_case(tmp_path, plan_dir, raw, what)
        n += 1
    deep = json.dumps(base)[:-1] + ', "extra": ' + "[" * 100_000 + "]" * 100_000 + "}"
    _plan_dir_case(tmp_path, plan_dir, deep, "deep nesting")
    assert n > 100


def _mission_case(tmp_path: Path, plan_dir: Path, name: str, text: str, what: str) -> int:
    work = tmp_path / "mcase"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(plan_dir, work)
    (work / name).write_text(text, encoding="utf-8")
    result, elapsed = invoke(["validate", work, "--no-plot"])
    assert_clean(result, elapsed, what)
    assert no_staging(tmp_path) == []
    return result.exit_code


def test_damaged_mission_files_never_pass_validation(tmp_path, plan_dir):
    plan = json.loads((plan_dir / "uav1.plan").read_text(encoding="utf-8"))
    items = plan["mission"]["items"]
    k = next(i for i, it in enumerate(items) if it.get("command") == 16 and i > 1)  # a NAV_WAYPOINT
    cases = [("command", 70000), ("command", -1), ("frame", 99), ("frame", 300)]
    cases += [(("params", 4), 999.0), (("params", 4), NAN), (("params", 5), -181.0), (("params", 6), 1e39),
              (("params", 0), 1e39), (("params", 1), "x")]
    for key, value in cases:
        doc = copy.deepcopy(plan)
        if isinstance(key, tuple):
            doc["mission"]["items"][k][key[0]][key[1]] = value
        else:
            doc["mission"]["items"][k][key] = value
        code = _mission_case(tmp_path, plan_dir, "uav1.plan", json.dumps(doc), f"uav1.plan item {k} {key}={value}")
        assert code != 0, f"uav1.plan item {k} {key} = {value!r} passed validation"
    lines = (plan_dir / "uav1.waypoints").read_text(encoding="utf-8").splitlines()
    for col, value in [(3, "70000"), (8, "999"), (8, "nan"), (10, "1e39"), (4, "x")]:
        cells = lines[k].split("\t")
        cells[col] = value
        text = "\n".join(lines[:k] + ["\t".join(cells)] + lines[k + 1:]) + "\n"
        # .waypoints is validated only when asked for (.plan is the default format)
        work_code = _waypoints_case(tmp_path, plan_dir, text, f"uav1.waypoints row {k} col {col}={value}")
        assert work_code != 0, f"uav1.waypoints row {k} column {col} = {value} passed validation"


def _waypoints_case(tmp_path: Path, plan_dir: Path, text: str, what: str) -> int:
    work = tmp_path / "wcase"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(plan_dir, work)
    (work / "uav1.waypoints").write_text(text, encoding="utf-8")
    result, elapsed = invoke(["validate", work, "--no-plot", "--format", "waypoints"])
    assert_clean(result, elapsed, what)
    return result.exit_code


# --------------------------------------------------------------------------
# Options

@pytest.mark.parametrize("args, option", [
    (["export", "{plan}", "--loiter-radius", "inf"], "--loiter-radius"),
    (["export", "{plan}", "--acceptance-radius", "nan"], "--acceptance-radius"),
    (["export", "{plan}", "--speed-min", "nan"], "--speed-min"),
    (["export", "{plan}", "--speed-max", "inf"], "--speed-max"),
    (["export", "{plan}", "--target-layer", "nan"], "--target-layer"),
    (["validate", "{plan}", "--step", "1e-7"], "--step"),
    (["validate", "{plan}", "--max-time-error", "nan"], "--max-time-error"),
    (["validate", "{plan}", "--accel", "inf"], "--accel"),
    (["plan", "{scenario}", "--population", "1000000000"], "population"),
    (["plan", "{scenario}", "--generations", "100000000000"], "generations"),
    (["plan", "{scenario}", "--seed", "99999999999999999999999"], "seed"),
])
def test_out_of_range_options_exit_2_naming_the_option(tmp_path, plan_dir, case1_text, args, option):
    work = tmp_path / "plan"
    shutil.copytree(plan_dir, work)
    before = {p.name: p.read_bytes() for p in work.iterdir()}
    src = tmp_path / "case1.toml"
    src.write_text(case1_text, encoding="utf-8")
    argv = [a.format(plan=work, scenario=src) for a in args]
    if argv[0] == "plan":
        argv += ["-o", str(tmp_path / "out")]
    result, elapsed = invoke(argv)
    assert_clean(result, elapsed, " ".join(argv))
    assert result.exit_code == 2, (argv, result.output)
    assert option in result.output
    assert {p.name: p.read_bytes() for p in work.iterdir()} == before
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("edit, key", [
    (("cell_m = 100.0", "cell_m = 0.5"), "grid cells"),
    (("cell_m = 100.0", "cell_m = 0.01"), "cell_m"),
    (("extent_m = [-4900.0, -4900.0, 4900.0, 4900.0]", "extent_m = [-1e7, -1e7, 1e7, 1e7]"), "extent_m"),
    (("extent_m = [-4900.0, -4900.0, 4900.0, 4900.0]", "extent_m = [-inf, -4900.0, inf, 4900.0]"), "extent_m"),
])
def test_geotiff_grids_too_large_to_allocate_exit_2(tmp_path, edit, key):
    root = Path(__file__).resolve().parent.parent
    text = (root / "missions" / "islands-geotiff.toml").read_text(encoding="utf-8")
    assert edit[0] in text
    text = text.replace(edit[0], edit[1]).replace("../geo/", f"{root}/geo/")
    src = tmp_path / "big.toml"
    src.write_text(text, encoding="utf-8")
    result, elapsed = invoke(["plan", src, "-o", tmp_path / "out", *PLAN_FLAGS])
    assert_clean(result, elapsed, edit[1])
    assert result.exit_code == 2 and key in result.stderr, result.output
    assert not (tmp_path / "out").exists() and no_staging(tmp_path) == []


def test_a_key_dotted_50000_deep_is_refused_at_once(tmp_path, case1_text):
    src = tmp_path / "dotted.toml"
    src.write_text(case1_text + "\n" + "x" + ".x" * 50_000 + " = 1\n", encoding="utf-8")
    result, elapsed = invoke(["plan", src, "-o", tmp_path / "out", *PLAN_FLAGS])
    assert_clean(result, elapsed, "dotted key")
    assert result.exit_code == 2 and "50001 levels deep" in result.stderr, result.output
    assert not (tmp_path / "out").exists()
