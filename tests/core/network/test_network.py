"""Networks: the shipped files, validation of bad files, the region (its raster: grid/)."""

from __future__ import annotations

import copy
import json
import math
import re

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString

from swarmcli.core.kernels import minor_loop as kernels
from swarmcli.core.network.vessels import load_network, parse_network
from swarmcli.errors import NetworkError

TREE5_NODES = {
    "in": (0, 0), "b1": (5, 0), "b2": (9.330, -2.5), "b3": (9.330, 2.5),
    "o1": (11.830, -6.830), "o2": (14.330, -2.5), "o3": (14.330, 2.5),
    "b4": (11.830, 6.830), "o4": (16.160, 9.330), "o5": (11.830, 11.830),
}
TREE5_VESSELS = {("in", "b1"), ("b1", "b2"), ("b1", "b3"), ("b2", "o1"), ("b2", "o2"),
                 ("b3", "o3"), ("b3", "b4"), ("b4", "o4"), ("b4", "o5")}


def tree5_doc() -> dict:
    return json.loads(load_network("tree5").text)


def test_tree5_is_the_design_network():
    net = load_network("tree5")
    assert {k: tuple(np.round(np.array(v) * 1e3, 6)) for k, v in net.nodes.items()} == {
        k: tuple(float(c) for c in v) for k, v in TREE5_NODES.items()}
    assert {(a, b) for a, b, _ in net.vessels} == TREE5_VESSELS
    assert all(w == pytest.approx(1e-3) for _, _, w in net.vessels)
    for a, b, _ in net.vessels:  # every vessel 5 mm long (to the 3 decimals of the design)
        assert math.dist(net.nodes[a], net.nodes[b]) == pytest.approx(5e-3, abs=2e-7)
    assert net.inlet == "in" and net.outlets == ("o1", "o2", "o3", "o4", "o5")
    assert net.goal == "o4" and net.polygon.geom_type == "Polygon"
    assert set(net.start_names) == {"clump", "branch", "split"}
    branch = net.regions["branch"]
    assert np.allclose(branch.center, (5e-3 + 1.5e-3 * math.cos(math.pi / 6),
                                       1.5e-3 * math.sin(math.pi / 6)), atol=1e-6)
    assert [s for _, s in net.start_plan("split")] == [0.5, 0.5]


def test_straight_and_y():
    straight = load_network("straight")
    assert straight.polygon.area == pytest.approx(10e-6)
    assert straight.outlets == ("out",)
    assert straight.regions["clump"].center == pytest.approx((1.5e-3, 0.0))
    assert straight.regions["clump"].size == pytest.approx(0.8e-3)
    y = load_network("y")
    assert y.outlets == ("up", "down")
    up, down = np.array(y.nodes["up"]), np.array(y.nodes["down"])
    assert up[0] == down[0] and up[1] == -down[1]
    assert math.degrees(math.atan2(up[1], up[0] - 5e-3)) == pytest.approx(30, abs=0.01)


@pytest.mark.parametrize("name", ["tree5", "straight", "y"])
def test_caps_are_flat_ends_on_the_wall(name):
    net = load_network(name)
    assert net.caps[0].label == "inlet" and net.cap_labels[1:] == net.outlets
    for cap in net.caps:
        seg = LineString([cap.a, cap.b])
        assert seg.length == pytest.approx(cap.width)
        assert net.polygon.boundary.buffer(1e-12).covers(seg)
        end = np.asarray(net.nodes[cap.node])
        assert np.allclose((np.asarray(cap.a) + cap.b) / 2, end)


def _mutate(fn):
    doc = tree5_doc()
    fn(doc)
    return json.dumps(doc)


def _set(key, value):
    return lambda d: d.__setitem__(key, value)


BAD_FILES = [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "must be a JSON object"),
    (_mutate(_set("version", 3)), "version 3 is not supported"),
    (_mutate(_set("version", 2)), "a 3-D network (format version 2"),
    (_mutate(_set("format", "other")), "'format' must be 'swarm-network'"),
    (_mutate(lambda d: d.pop("inlet")), "missing required key 'inlet'"),
    (_mutate(lambda d: d["vessels"].append({"from": "b4", "to": "b9", "width": 1})),
     "unknown node 'b9'"),
    (_mutate(lambda d: (d["nodes"].__setitem__("b1x", [5, 0]),
                        d["vessels"].append({"from": "b1", "to": "b1x", "width": 1}))),
     "zero length"),
    (_mutate(lambda d: d["vessels"][0].__setitem__("width", -1)), "width = -1"),
    (_mutate(lambda d: d["vessels"].append({"from": "b1", "to": "in", "width": 1})),
     "listed twice"),
    (_mutate(_set("inlet", "b1")), "must end exactly one vessel"),
    (_mutate(_set("outlets", ["o1", "zz"])), "outlet 'zz' is not a node"),
    (_mutate(_set("outlets", [])), "non-empty list"),
    (_mutate(_set("goal", "b2")), "goal 'b2' is not one of the outlets"),
    (_mutate(lambda d: (d["nodes"].update(p=[30, 30], q=[35, 30]),
                        d["vessels"].append({"from": "p", "to": "q", "width": 1}))),
     "cannot be reached from the inlet"),
    (_mutate(lambda d: d["nodes"].__setitem__("o1", ["x", 0])), "node 'o1' = 'x' is not a number"),
    (_mutate(lambda d: d["start_regions"]["clump"].__setitem__("center", [1.5, 5])),
     "outside the vessels"),
    (_mutate(lambda d: d["starts"]["split"].__setitem__("elsewhere", 1)),
     "unknown start region 'elsewhere'"),
    # Two outlets of b2 so close in angle that their vessels overlap at the caps.
    (_mutate(lambda d: d["nodes"].__setitem__("o1", [14.2, -3.4])), "merges 'o1' with 'o2'"),
    ("[" * 100_000, "not usable JSON"),
    (_mutate(lambda d: d["nodes"].__setitem__("o5", [10 ** 400, 0])), "node 'o5' = too large"),
    ('{"format": "swarm-network", "format": "swarm-network"}', "key 'format' appears twice"),
    ('{"format": "swarm-network", "version": NaN}', "NaN is not a number JSON allows"),
    (_mutate(_set("version", True)), "version True is not supported"),
    (_mutate(_set("version", 1.0)), "version 1.0 is not supported"),
    (_mutate(lambda d: d["vessels"][0].__setitem__("from", ["in"])), "unknown node ['in']"),
    (_mutate(lambda d: d["vessels"][0].__setitem__("width", 1e-300)),
     "width = 1e-300; allowed: 0.01 to 1000"),
    (_mutate(lambda d: d["nodes"].__setitem__("o5", [1e6, 0])), "allowed: -10000 to 10000"),
    (_mutate(lambda d: d["start_regions"]["clump"].__setitem__("size", 1e400)),
     "Infinity is not a number JSON allows"),
    (_mutate(lambda d: d["start_regions"]["clump"].__setitem__("size", 10 ** 400)),
     "size = too large"),
    (_mutate(lambda d: d["starts"]["split"].__setitem__("clump", "half")),
     "share of 'clump' = 'half' is not a number"),
    (_mutate(_set("goal", ["o4"])), "is not one of the outlets"),
]


@pytest.mark.parametrize(("text", "expected"), BAD_FILES)
def test_bad_network_files_get_one_clear_line(text, expected):
    with pytest.raises(NetworkError) as info:
        parse_network(text, source="bad.json")
    message = str(info.value)
    assert message.startswith("network file bad.json: ")
    assert expected in message


def test_outlet_blocked_by_a_vessel_beyond_it_is_rejected():
    doc = {"format": "swarm-network", "version": 1,
           "nodes": {"in": [0, 0], "b": [5, 0], "out": [10, 0], "c": [5, 4], "e": [10.055, 4],
                     "f": [10.055, -2]},
           "vessels": [{"from": a, "to": b, "width": w} for a, b, w in
                       [("in", "b", 1), ("b", "out", 1), ("b", "c", 1), ("c", "e", 1),
                        ("e", "f", 0.1)]],
           "inlet": "in", "outlets": ["out"]}
    # A 0.1 mm vessel runs 5 um beyond the cap of `out`.
    with pytest.raises(NetworkError, match="end cap of 'out' is blocked"):
        parse_network(json.dumps(doc))
    doc["nodes"].update(e=[11.0, 4], f=[11.0, -2])  # 0.95 mm beyond: fine
    assert parse_network(json.dumps(doc)).outlets == ("out",)


def test_a_gentle_bend_is_one_region():
    """Mitre fills overlap their strips, so rounding leaves no hairline gap in the union."""
    doc = {"format": "swarm-network", "version": 1,
           "nodes": {"a": [-11.165, 14.551], "b": [-13.977, 15.25], "c": [-15.997, 15.907]},
           "vessels": [{"from": "a", "to": "b", "width": 0.92},
                       {"from": "b", "to": "c", "width": 0.92}],
           "inlet": "a", "outlets": ["c"]}
    net = parse_network(json.dumps(doc))
    assert net.polygon.geom_type == "Polygon" and len(net.pieces) == 4


def test_unknown_network_name():
    with pytest.raises(NetworkError, match="neither a shipped network"):
        load_network("no-such-network")


def test_a_bend_gets_a_mitre():
    doc = {"format": "swarm-network", "version": 1, "nodes": {"a": [0, 0], "b": [5, 0],
           "c": [5, 5]}, "vessels": [{"from": "a", "to": "b", "width": 1},
                                     {"from": "b", "to": "c", "width": 1}],
           "inlet": "a", "outlets": ["c"]}
    net = parse_network(json.dumps(doc))
    # The outer corner of the bend is filled up to the mitre point (5.5, -0.5) mm.
    assert net.polygon.covers(shapely.Point(5.49e-3, -0.49e-3))
    assert net.polygon.area == pytest.approx(10e-6, rel=1e-9)  # overlap 0.25, mitre 0.25 mm^2
    assert "clump" in net.regions  # default start region


def test_network_text_is_kept_verbatim():
    net = load_network("y")
    assert json.loads(net.text)["name"] == "y"
    assert len(net.content_hash) == 64
    doc = copy.deepcopy(json.loads(net.text))
    doc["description"] = "changed"
    assert parse_network(json.dumps(doc)).content_hash != net.content_hash


def _tapering_chain(widths_mm, bend_deg=0.0):
    """A chain of vessels along x (each 3 mm), vessel k tapering from widths_mm[k] to
    widths_mm[k + 1]; the last ones bent up by bend_deg at each node."""
    nodes, x, y, angle = {"n0": [0.0, 0.0]}, 0.0, 0.0, 0.0
    vessels = []
    for k in range(len(widths_mm) - 1):
        x, y = x + 3 * math.cos(angle), y + 3 * math.sin(angle)
        nodes[f"n{k + 1}"] = [x, y]
        vessels.append({"from": f"n{k}", "to": f"n{k + 1}", "width": widths_mm[k],
                        "width_to": widths_mm[k + 1]})
        angle += math.radians(bend_deg)
    return {"format": "swarm-network", "version": 1, "name": "taper", "nodes": nodes,
            "vessels": vessels, "inlet": "n0", "outlets": [f"n{len(widths_mm) - 1}"]}


def test_a_tapering_vessel_is_a_trapezoid_and_a_chain_of_them_has_no_steps():
    """width_to (schemas/network-v1.md): a vessel as wide as `width` at its from node and
    `width_to` at its to node is a trapezoid; a straight chain of tapering vessels whose widths
    agree at their shared nodes is one trapezoid, without a ledge at any node."""
    net = parse_network(json.dumps(_tapering_chain([1.0, 0.8, 0.6, 0.4])))
    whole = shapely.Polygon([(0, -0.5e-3), (9e-3, -0.2e-3), (9e-3, 0.2e-3), (0, 0.5e-3)])
    assert net.polygon.symmetric_difference(whole).area < 1e-15  # m^2: the same region
    assert net.tapers and net.min_width() == pytest.approx(0.4e-3)
    assert net.max_width() == pytest.approx(1.0e-3)
    assert [c.width for c in net.caps] == pytest.approx([1.0e-3, 0.4e-3])  # inlet, outlet
    assert [round(w * 1e3, 9) for _, _, w in net.vessels] == [0.8, 0.6, 0.4]  # the narrower
    # a bent chain: no vertex of the outline lies off the two straight walls at a node
    bent = parse_network(json.dumps(_tapering_chain([1.0, 0.9, 0.8, 0.7], bend_deg=10)))
    assert bent.polygon.is_valid and len(bent.polygon.interiors) == 0


def test_a_vessel_without_width_to_is_as_before():
    doc = json.loads(load_network("y").text)
    same = copy.deepcopy(doc)
    for v in same["vessels"]:
        v["width_to"] = v["width"]
    a, b = load_network("y"), parse_network(json.dumps(same))
    assert not a.tapers and not b.tapers
    assert np.array_equal(a.pieces, b.pieces) and a.polygon.equals(b.polygon)
    bad = copy.deepcopy(doc)
    bad["vessels"][0]["width_to"] = -1
    with pytest.raises(NetworkError, match="width_to"):
        parse_network(json.dumps(bad))


def test_poiseuille_refuses_a_tapering_network_and_a_trial_runs_on_it():
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.core.flow.field import analytic_flow
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.model.params import Params
    from swarmcli.errors import FlowFieldError

    net = parse_network(json.dumps(_tapering_chain([1.0, 0.8, 0.6], bend_deg=15)))
    raster = rasterise(net)
    with pytest.raises(FlowFieldError, match="one width each"):
        analytic_flow(raster, "poiseuille", 0.005)
    sim = Simulation(Params(particles=200, flow_m_per_s=0.005, duration_s=2.0), raster,
                     analytic_flow(raster, "uniform", 0.005))
    sim.run(lambda t: (0.0, 0.3))  # pressed on the wall as they go
    out = sim.outcome()
    assert out.outlets["n2"] + out.in_network == 200 and out.outlets["n2"] > 0
    inside = sim.status == kernels.ACTIVE
    assert raster.contains(sim.positions[inside]).all()


def _width_step(widths_mm: tuple[float, float], bend_deg: float = 0.0) -> dict:
    """Two vessels of the given widths, 5 mm each, meeting at node j (bent by bend_deg)."""
    a = math.radians(bend_deg)
    return {"format": "swarm-network", "version": 1, "name": "step",
            "nodes": {"in": [0, 0], "j": [5, 0], "out": [5 + 5 * math.cos(a), 5 * math.sin(a)]},
            "vessels": [{"from": "in", "to": "j", "width": widths_mm[0]},
                        {"from": "j", "to": "out", "width": widths_mm[1]}],
            "inlet": "in", "outlets": ["out"]}


def _turns_deg(polygon) -> np.ndarray:
    """How far the outline turns at each vertex (degrees)."""
    ring = np.asarray(polygon.exterior.coords)[:-1]
    d = np.diff(np.vstack([ring, ring[:1]]), axis=0)
    ang = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    return np.abs((np.diff(np.concatenate([ang, ang[:1]])) + 180) % 360 - 180)


def test_a_width_step_gets_a_ramp_instead_of_a_ledge():
    """Where a 1.0 mm vessel meets a 0.8 mm one, the wider one's corners stand out 0.1 mm past
    the narrower one's walls; a ramp 0.6 mm long (RAMP_LENGTH) fills each ledge, so the outline
    turns by less than 10 degrees anywhere but at the four corners of the caps."""
    net = parse_network(json.dumps(_width_step((1.0, 0.8))))
    assert net.width_steps == 2
    mm = 1e-3
    assert net.polygon.covers(shapely.Point(5.3 * mm, 0.44 * mm))  # under the ramp (0.45)
    assert not net.polygon.covers(shapely.Point(5.3 * mm, 0.46 * mm))
    assert not net.polygon.covers(shapely.Point(5.7 * mm, -0.41 * mm))  # past it: wall at 0.4
    turns = _turns_deg(net.polygon)
    assert np.sort(turns)[-4:] == pytest.approx([90] * 4, abs=1) and np.sort(turns)[-5] < 10
    # the same, bent either way, and the narrower vessel first: one region, no spike
    for widths, bend in (((1.0, 0.8), 20), ((1.0, 0.8), -20), ((0.7, 1.0), 15), ((0.7, 1.0), 2)):
        bent = parse_network(json.dumps(_width_step(widths, bend)))
        assert bent.width_steps >= 1 and bent.polygon.is_valid
        assert len(bent.polygon.interiors) == 0 and np.sort(_turns_deg(bent.polygon))[-5] < 30


def test_vessels_of_one_width_get_no_ramp():
    for name in ("tree5", "y", "straight"):
        assert load_network(name).width_steps == 0
    net = parse_network(json.dumps(_width_step((1.0, 1.0), bend_deg=30)))
    assert net.width_steps == 0 and len(net.pieces) == 4  # two strips and the mitre


def test_chains_pressed_on_the_wall_pass_a_width_step(monkeypatch):
    """Pushed up against the wall and along the vessel, chains slide over the ramp where the
    vessel narrows; with the ledge the ramp replaces (RAMP_MIN made huge), most are held."""
    from swarmcli.core.engine.simulation import Simulation
    from swarmcli.core.flow.field import analytic_flow
    from swarmcli.core.grid.raster import rasterise
    from swarmcli.core.model.params import Params
    from swarmcli.core.network import geometry

    def outcome():
        raster = rasterise(parse_network(json.dumps(_width_step((1.0, 0.8)))))
        sim = Simulation(Params(particles=300, flow_m_per_s=0.002, duration_s=30.0, seed=3),
                         raster, analytic_flow(raster, "poiseuille", 0.002))
        return sim.run(lambda t: (0.4, 0.4))  # T/m: 400 mT/m along the vessel and up

    assert outcome().outlets["out"] == 300
    monkeypatch.setattr(geometry, "RAMP_MIN", math.inf)
    ledge = outcome()
    assert ledge.outlets["out"] < 150 and ledge.in_network > 150


def _straight_doc(**changes) -> dict:
    doc = {"format": "swarm-network", "version": 1, "name": "s", "units": "mm",
           "nodes": {"in": [0, 0], "out": [10, 0]},
           "vessels": [{"from": "in", "to": "out", "width": 1.0}],
           "inlet": "in", "outlets": ["out"]}
    doc.update(changes)
    return doc


@pytest.mark.parametrize(("changes", "says"), [
    ({"units": "furlongs"}, "'units' 'furlongs'; allowed: \"mm\""),
    ({"units": 3}, "'units' '3'; allowed"),
    ({"name": "n" * 5000}, "(5000 characters)'; allowed: a short name of 1 to 200"),
    ({"name": ""}, "'name' ''; allowed"),
])
def test_units_other_than_mm_and_names_not_short_are_refused(changes, says):
    """schemas/network-v1.md: coordinates are always mm, so a file saying otherwise would be
    read wrongly; a name is short (the fuzz of issue 29 gave 5000 characters)."""
    with pytest.raises(NetworkError, match=re.escape(says)):
        parse_network(json.dumps(_straight_doc(**changes)))

