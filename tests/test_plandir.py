"""The plan directory's contract (uavmission.plandir): what `plan` writes is
read back to the same document and the same bytes, and a damaged value is
refused naming the file and the key."""

from __future__ import annotations

import json
import warnings

import pytest

from uavmission.errors import PlanDirError
from uavmission.pipeline import write_plan_dir
from uavmission.plandir import PLAN_SCHEMA, load_plan_doc, plan_json_text, save_plan_doc
from uavmission.planner.run import plan
from uavmission.scenario import load_scenario, resolve

from conftest import MISSIONS


@pytest.fixture(scope="module")
def small_plan_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("plandir") / "p"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        write_plan_dir(plan(resolve(load_scenario(MISSIONS / "paper-case2.toml")), generations=5), d, images=False)
    return d


def test_plan_json_reads_back_to_the_same_bytes(small_plan_dir, tmp_path):
    text = (small_plan_dir / "plan.json").read_text(encoding="utf-8")
    doc = load_plan_doc(small_plan_dir)
    assert doc.schema_ == PLAN_SCHEMA and doc.names == ("uav1", "uav2", "uav3")
    assert plan_json_text(doc) == text
    assert doc.missions is not None and [u.name for u in doc.missions.uavs] == list(doc.names)
    out = tmp_path / "copy"
    save_plan_doc(out, doc)
    assert (out / "plan.json").read_text(encoding="utf-8") == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy"]  # no staging directory left behind


def test_recorded_times_follow_from_points_and_speeds(small_plan_dir):
    doc = load_plan_doc(small_plan_dir)
    doc.check_times()
    u = doc.uavs[0]
    bad = doc.model_copy(update={"uavs": [u.model_copy(update={"waypoints": [
        w.model_copy(update={"t_s": w.t_s + (5.0 if k == 2 else 0.0)}) for k, w in enumerate(u.waypoints)]})]
        + list(doc.uavs[1:])})
    with pytest.raises(PlanDirError, match=r"uavs\[0\] \('uav1'\) waypoint 2: t_s = .* edited or damaged"):
        bad.check_times()


@pytest.mark.parametrize("edit, fragments", [
    (lambda d: d["missions"]["uavs"][1].__setitem__("sysid", d["missions"]["uavs"][0]["sysid"]),
     ["missions.uavs[1]: sysid 1 repeats uavs[0]"]),
    (lambda d: d["uavs"][2].__setitem__("sysid", 300), ["uavs[2].sysid = 300", "<= 255"]),
    (lambda d: d["uavs"][0]["waypoints"][1].__setitem__("speed_m_s", True), ["uavs[0].waypoints[1].speed_m_s = True"]),
    (lambda d: d["missions"]["uavs"][0]["files"].__setitem__("plan", "../x.plan"), ["files.plan = '../x.plan'"]),
    (lambda d: d.__setitem__("extra_key", 1), ["extra_key = 1", "unknown key"]),
    (lambda d: d["uavs"][1]["waypoints"].__delitem__(slice(1, None)), ["uavs[1].waypoints", "at least 2"]),
    (lambda d: d["uavs"][1]["waypoints"][2].__setitem__("t_s", 0.5), ["uavs[1].waypoints: the times t_s must increase"]),
    (lambda d: d["uavs"][1].__setitem__("name", "uav1"), ["plan.json: uavs[1]: name 'uav1' repeats uavs[0]"]),
])
def test_damaged_values_name_the_file_and_key(small_plan_dir, tmp_path, edit, fragments):
    doc = json.loads((small_plan_dir / "plan.json").read_text(encoding="utf-8"))
    edit(doc)
    d = tmp_path / "p"
    d.mkdir()
    (d / "plan.json").write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(PlanDirError) as exc:
        load_plan_doc(d)
    msg = str(exc.value)
    assert str(d / "plan.json") in msg
    for f in fragments:
        assert f in msg, msg


def test_a_plan_recorded_with_wider_planning_limits_still_loads(small_plan_dir, tmp_path):
    # Earlier versions planned with populations up to 100000, 4096 cells a side, any seed and
    # segments down to a millimetre; their plan directories stay readable by every later stage.
    raw = json.loads((small_plan_dir / "plan.json").read_text(encoding="utf-8"))
    res = raw["scenario"]["resolved"]
    res["de"].update(population=3000, seed=2**64)
    res["terrain"]["cells"] = 4096
    res["path"]["seg_length_m"] = [0.5, res["path"]["seg_length_m"][1]]
    d = tmp_path / "old"
    d.mkdir()
    (d / "plan.json").write_text(json.dumps(raw), encoding="utf-8")
    doc = load_plan_doc(d)
    assert doc.scenario.resolved.de.population == 3000
    # ...but planning with them is refused, naming the key and what planning allows.
    from uavmission.errors import ScenarioError
    from uavmission.scenario import LoadedScenario

    with pytest.raises(ScenarioError, match=r"de\.population: 3000: allowed for planning is 4\.\.2000"):
        resolve(LoadedScenario(doc.scenario.resolved, None, "old"))
