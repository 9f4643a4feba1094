"""Built-in scenarios and the scenario file format."""

import json

import pytest

from hybrid_drive.sim import BUILTIN_SCENARIOS, ScenarioError, load_scenario

PAPER = {"paper-a": (50, 3.5), "paper-b": (80, 3.5), "paper-c": (100, 3.5),
         "paper-d": (200, 3.5), "paper-e": (100, 4.0), "paper-f": (100, 4.0)}


def test_builtins_are_all_there():
    expected = set(PAPER) | {"lane-keep-straight", "curved-highway", "iso3888-double-lane-change",
                             "nav-change-left", "nav-change-right"}
    assert expected <= set(BUILTIN_SCENARIOS)


@pytest.mark.parametrize("name", sorted(PAPER))
def test_paper_scenarios_match_the_paper(name):
    sc = BUILTIN_SCENARIOS[name]
    distance, width = PAPER[name]
    assert sc.road.lanes == 2 and sc.road.lane_width_m == width
    assert sc.desired_speed_mps == pytest.approx(40 / 3.6)
    assert [ob.distance_m for ob in sc.obstacles] == [distance, distance]
    assert all(ob.reveal_time_s[1] > ob.reveal_time_s[0] for ob in sc.obstacles)  # random


def test_curved_highway_radius_and_speed():
    sc = BUILTIN_SCENARIOS["curved-highway"]
    radii = [1 / abs(seg.curvature) for seg in sc.road.segments if seg.kind == "arc"]
    assert min(radii) >= 250 and sc.desired_speed_mps == pytest.approx(80 / 3.6)
    assert {seg.kind for seg in sc.road.segments} == {"straight", "clothoid", "arc"}


TOML = """
name = "my-test"
desired_speed_kmh = 50
duration_s = 40
[road]
lanes = 3
lane_width_m = 3.75
segments = [{ kind = "straight", length_m = 200 }, { kind = "clothoid", length_m = 50 },
            { kind = "arc", length_m = 200, radius_m = 300, direction = "right" }]
[[obstacles]]
lane = 1
distance_m = 60
reveal_time_s = [1, 3]
[[navigation]]
at_s_m = 100
command = "left"
"""


def test_load_toml_and_json(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(TOML)
    sc = load_scenario(str(path))
    assert sc.name == "my-test" and sc.road.lanes == 3
    assert sc.road.segments[2].curvature == pytest.approx(-1 / 300)
    assert sc.obstacles[0].reveal_time_s == (1.0, 3.0)
    assert sc.navigation[0].at_s_m == 100
    data = {"road": {"segments": [{"kind": "straight", "length_m": 300}]},
            "obstacles": [{"lane": 0, "distance_m": 40, "reveal_time_s": 2}]}
    jpath = tmp_path / "j.json"
    jpath.write_text(json.dumps(data))
    sc = load_scenario(str(jpath))
    assert sc.name == "j" and sc.obstacles[0].reveal_time_s == (2.0, 2.0)


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["road"].update(lane_width_m=-3.5), "lane_width_m"),
    (lambda d: d.update(desired_speed_kmh=-10), "desired_speed_kmh"),
    (lambda d: d["obstacles"][0].update(distance_m=-5), "distance_m"),
    (lambda d: d["obstacles"][0].update(distance_m=2), "behind the car"),
    (lambda d: d["obstacles"][0].update(lane=5), r"obstacles\[0\].lane"),
    (lambda d: d.update(start_lane=2), "start_lane"),
    (lambda d: d.update(colour="red"), "unknown key colour"),
    (lambda d: d["road"]["segments"][0].update(kind="spiral"), "kind"),
    (lambda d: d["road"]["segments"][0].update(length_m="long"), "length_m"),
    (lambda d: d.update(navigation=[{"command": "up", "time_s": 1}]), "command"),
    (lambda d: d.update(navigation=[{"command": "left"}]), "exactly one of"),
])
def test_invalid_files_name_the_problem(tmp_path, edit, match):
    data = {"road": {"lanes": 2, "segments": [{"kind": "straight", "length_m": 300}]},
            "obstacles": [{"lane": 0, "distance_m": 40}]}
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ScenarioError, match=match):
        load_scenario(str(path))


def test_unknown_and_malformed(tmp_path):
    with pytest.raises(ScenarioError, match="unknown scenario 'paper-z'"):
        load_scenario("paper-z")
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(str(tmp_path / "missing.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text("road = [[[")
    with pytest.raises(ScenarioError, match="malformed"):
        load_scenario(str(bad))
