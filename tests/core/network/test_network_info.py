"""network_info: the figures of swarm network show and the problems of swarm network check."""

from __future__ import annotations

import copy
import json

import pytest

from swarmcli.core.network.info import check_network, loops, overlapping_vessels, summary
from swarmcli.core.network.vessels import load_network, parse_network, validate_network
from swarmcli.errors import NetworkError

# A loop (a-b-d-c) and a dead end (x), 1 mm vessels; in mm.
LOOPED = {
    "format": "swarm-network", "version": 1, "name": "looped",
    "nodes": {"in": [0, 0], "a": [5, 0], "b": [10, 3], "c": [10, -3], "d": [15, 0],
              "out": [20, 0], "x": [10, 8]},
    "vessels": [{"from": f, "to": t, "width": 1.0} for f, t in
                (("in", "a"), ("a", "b"), ("a", "c"), ("b", "d"), ("c", "d"), ("d", "out"),
                 ("b", "x"))],
    "inlet": "in", "outlets": ["out"],
}

# Five problems at once: an outlet with two vessels (d), vessels 1 (j-u) and 3 (d-e) crossing
# without a common node, j-u narrower than 5 cells of 20 um, a start region far outside, one
# half outside.
BROKEN = {
    "format": "swarm-network", "version": 1,
    "nodes": {"in": [0, 0], "j": [5, 0], "u": [15, 5], "d": [10, -4], "e": [10, 8]},
    "vessels": [{"from": "in", "to": "j", "width": 1.0}, {"from": "j", "to": "u", "width": 0.08},
                {"from": "j", "to": "d", "width": 1.0}, {"from": "d", "to": "e", "width": 1.0}],
    "inlet": "in", "outlets": ["u", "d"],
    "start_regions": {"clump": {"center": [1.5, 0], "size": 0.8},
                      "far": {"center": [30, 30], "size": 0.8},
                      "edge": {"center": [1.5, 0.5], "size": 0.8}},
}


def test_tree5_figures():
    info = summary(load_network("tree5"))
    assert info["narrowest_vessel"]["width_mm"] == pytest.approx(1.0)
    assert info["max_minor_step_mm"] == pytest.approx(0.25)
    assert info["max_grid_spacing_um"] == pytest.approx(200.0)
    assert info["outlets"] == ["o1", "o2", "o3", "o4", "o5"]
    assert info["goal"] == "o4"
    assert info["loop_count"] == 0 and info["loops"] == [] and info["dead_ends"] == []
    assert [v["length_mm"] for v in info["vessels"]] == pytest.approx([5.0] * 9, abs=1e-3)
    assert info["start_regions"]["branch"]["angle_deg"] == pytest.approx(30)
    assert info["starts"] == {"split": {"clump": 0.5, "branch": 0.5}}


def test_loop_and_dead_end():
    info = summary(parse_network(json.dumps(LOOPED), "looped.json"))
    assert info["loop_count"] == 1
    assert len(info["loops"]) == 1 and sorted(info["loops"][0]) == ["a", "b", "c", "d"]
    assert info["dead_ends"] == ["x"]


def test_cycle_basis_of_two_loops_in_two_components():
    nodes = {k: (float(i), 0.0) for i, k in enumerate("abcdefg")}
    vessels = tuple((a, b, 1.0) for a, b in ("ab", "bc", "ca", "de", "ef", "fd", "dg", "ga"))
    cycles = loops(nodes, vessels)
    assert len(cycles) == len(vessels) - len(nodes) + 1 == 2
    for cycle in cycles:  # each is closed by vessels of the graph
        edges = {frozenset(v[:2]) for v in vessels}
        around = zip(cycle, cycle[1:] + cycle[:1], strict=True)
        assert all(frozenset((p, q)) in edges for p, q in around)


@pytest.mark.parametrize("name", ["tree5", "straight", "y"])
def test_shipped_networks_have_no_problems(name):
    network = load_network(name)
    result = check_network(network.text, network.source)
    assert result.problems == [] and result.network is not None


def test_every_problem_is_listed():
    problems = check_network(json.dumps(BROKEN), "broken.json").problems
    assert len(problems) == 5, problems
    text = "\n".join(problems)
    assert "outlet 'd' must end exactly one vessel, but 2 vessels meet there" in text
    assert "start region 'far' lies (almost) outside the vessels" in text
    assert "vessels 1 (j-u) and 3 (d-e) overlap but share no node" in text
    assert "vessel 1 (j-u) is 0.08 mm wide, narrower than the grid allows" in text
    assert "start region 'edge' reaches outside the vessels: 50%" in text


def test_first_problem_is_load_networks():
    with pytest.raises(NetworkError) as e:
        parse_network(json.dumps(BROKEN), "broken.json")
    first = validate_network(json.dumps(BROKEN)).problems[0]
    assert str(e.value) == f"network file broken.json: {first}"


def test_grid_spacing_decides_narrow():
    doc = copy.deepcopy(LOOPED)
    doc["vessels"][6]["width"] = 0.3
    text = json.dumps(doc)
    assert check_network(text, spacing_m=20e-6).problems == []
    (problem,) = check_network(text, spacing_m=70e-6).problems
    assert problem.startswith("vessel 6 (b-x) is 0.3 mm wide") and "at most 60 um" in problem


def test_chain_of_short_vessels_is_no_overlap():
    # a bend digitised as 0.2 mm vessels of 1 mm width: strips overlap their neighbours'
    # neighbours, which is no short cut
    pts = [(0.2 * k, 0.0) for k in range(11)] + [(2.0, 0.2 * k) for k in range(1, 11)]
    nodes = {f"n{k}": (x * 1e-3, y * 1e-3) for k, (x, y) in enumerate(pts)}
    vessels = tuple((f"n{k}", f"n{k + 1}", 1e-3) for k in range(len(pts) - 1))
    assert overlapping_vessels(nodes, vessels) == []


def test_missing_keys_and_bad_node_all_listed():
    doc = copy.deepcopy(LOOPED)
    del doc["inlet"], doc["outlets"]
    doc["nodes"]["x"] = [1, "two"]
    problems = check_network(json.dumps(doc)).problems
    assert problems == ["missing required key 'inlet'", "missing required key 'outlets'",
                        "node 'x' = 'two' is not a number"]


def test_bad_json_is_one_problem():
    (problem,) = check_network('{"format": "swarm-network",').problems
    assert problem.startswith("not valid JSON (")


def test_outlet_not_free_end_alone():
    doc = copy.deepcopy(LOOPED)
    doc["outlets"] = ["out", "b"]
    assert check_network(json.dumps(doc)).problems == [
        "outlet 'b' must end exactly one vessel, but 3 vessels meet there"]
