"""The end-cap checks with spatial indices (geometry.CapChecks) find what the brute-force
checks found: the same problems, in the same order, on small random networks and on combs
with faults, in both the collecting (``network check``) and the strict (``load_network``)
mode. The reference below is the previous, quadratic code: every cap against the whole
boundary and region, every pair of caps."""

from __future__ import annotations

import json
import math
import random

import numpy as np
import pytest
from shapely.affinity import translate
from shapely.geometry import LineString, Polygon

from swarmcli.core.network import vessels as vessels_module
from swarmcli.core.network.geometry import Cap, cap_extension, end_cap, end_caps
from swarmcli.core.network.vessels import parse_network, validate_network
from swarmcli.errors import NetworkError


def brute_check_caps(caps: tuple[Cap, ...], polygon: Polygon, pieces: np.ndarray,
                     vessels: tuple) -> None:
    boundary = polygon.boundary
    tol = 1e-9
    label_of = {c.node: c.label for c in caps}
    for cap in caps:
        seg = LineString([cap.a, cap.b])
        if seg.difference(boundary.buffer(tol)).length > tol:
            for (a, b, _), rect in zip(vessels, pieces, strict=False):
                if cap.node not in (a, b) and seg.intersection(Polygon(rect)).length > tol:
                    others = [label_of[e] for e in (a, b) if e in label_of]
                    merge = f"; it merges {cap.label!r} with {others[0]!r}" if others else ""
                    raise NetworkError(f"end cap of {cap.label!r} is not on the wall: vessel "
                                       f"{a}-{b} overlaps it{merge}")
            raise NetworkError(f"end cap of {cap.label!r} is not on the vessel wall")
        ext = cap_extension(cap, cap.width / 2)
        beyond = translate(ext, *(np.asarray(cap.outward) * 10 * tol))
        if beyond.intersection(polygon).area > 1e-9 * ext.area:
            raise NetworkError(f"end cap of {cap.label!r} is blocked: another vessel lies "
                               "within half a width beyond it")
    for i, ci in enumerate(caps):
        for cj in caps[i + 1:]:
            if cap_extension(ci, ci.width / 2).distance(cap_extension(cj, cj.width / 2)) <= tol:
                raise NetworkError(f"{ci.label!r} and {cj.label!r} merge: their end caps "
                                   "touch or overlap")


def brute_collect(caps, polygon, pieces, vessels, problems) -> None:
    bad: list[Cap] = []
    while True:
        try:
            brute_check_caps((*(c for c in caps if c not in bad), *bad), polygon, pieces,
                             vessels)
            return
        except NetworkError as e:
            message = str(e)
        culprit = next((c for c in caps if c not in bad
                        and message.startswith(f"end cap of {c.label!r} ")), None)
        if culprit is None:
            break
        problems.add(message)
        bad.append(culprit)
    sound = [c for c in caps if c not in bad]
    for i, ci in enumerate(sound):
        for cj in sound[i + 1:]:
            problems.attempt(brute_check_caps, (ci, cj), polygon, pieces, vessels)


def random_tree(seed: int) -> str:
    """A tree grown at random: crossings, caps on other vessels, caps side by side."""
    rng = random.Random(seed)
    nodes = {"in": [0.0, 0.0], "n0": [2.0, 0.0]}
    vessels = [{"from": "in", "to": "n0", "width": 0.3}]
    for k in range(1, rng.randint(5, 14)):
        parent = rng.choice([n for n in nodes if n != "in"])
        angle, length = rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 2.5)
        x, y = nodes[parent]
        nodes[f"n{k}"] = [round(x + length * math.cos(angle), 3),
                          round(y + length * math.sin(angle), 3)]
        vessels.append({"from": parent, "to": f"n{k}", "width": round(rng.uniform(0.05, 0.5), 3)})
    degree = {n: 0 for n in nodes}
    for v in vessels:
        degree[v["from"]] += 1
        degree[v["to"]] += 1
    outlets = [n for n, d in degree.items() if d == 1 and n != "in"]
    return json.dumps({"format": "swarm-network", "version": 1, "nodes": nodes,
                       "vessels": vessels, "inlet": "in", "outlets": outlets})


def faulty_comb(outlets: int, seed: int) -> str:
    """A comb (a trunk with a branch up or down at each node) whose branches are at random
    too close (their caps merge), crossed by the next (a cap not on the wall) or blocked by a
    short stub beyond them, or faced by another outlet just beyond them (their caps merge)."""
    rng = random.Random(seed)
    nodes, vessels, previous, x, side = {"in": [0.0, 0.0]}, [], "in", 0.0, 1.0
    names = []
    for k in range(outlets - 1):
        step = rng.choice((0.5, 0.5, 0.5, 0.12))  # 0.12: side by side with the branch before
        x += step
        side = side if step < 0.5 else -side
        nodes[f"j{k}"] = [round(x, 3), 0.0]
        tip = [round(x + rng.choice((0.0, 0.0, 0.0, 0.6)), 3), side]  # 0.6: crosses the next
        nodes[f"o{k}"] = tip
        vessels += [{"from": previous, "to": f"j{k}", "width": 0.1},
                    {"from": f"j{k}", "to": f"o{k}", "width": 0.1}]
        names.append(f"o{k}")
        if rng.random() < 0.1:  # a stub across the space just beyond the cap
            nodes[f"s{k}"] = [tip[0] - 0.1, tip[1] + side * 0.08]
            nodes[f"t{k}"] = [tip[0] + 0.1, tip[1] + side * 0.08]
            nodes[f"u{k}"] = [tip[0] + 0.1, 0.0]
            vessels += [{"from": f"s{k}", "to": f"t{k}", "width": 0.05},
                        {"from": f"t{k}", "to": f"u{k}", "width": 0.05},
                        {"from": f"u{k}", "to": f"j{k}", "width": 0.05}]
            names.append(f"s{k}")
        elif rng.random() < 0.15:  # an outlet facing this one, 0.08 mm beyond it: they merge
            nodes[f"q{k}"] = [tip[0] + 0.3, 1.6 * side]
            nodes[f"g{k}"] = [tip[0], 1.6 * side]
            nodes[f"h{k}"] = [tip[0], 1.08 * side]
            vessels += [{"from": f"j{k}", "to": f"q{k}", "width": 0.1},
                        {"from": f"q{k}", "to": f"g{k}", "width": 0.1},
                        {"from": f"g{k}", "to": f"h{k}", "width": 0.1}]
            names.append(f"h{k}")
        previous = f"j{k}"
    nodes["end"] = [round(x + 0.5, 3), 0.0]
    vessels.append({"from": previous, "to": "end", "width": 0.1})
    return json.dumps({"format": "swarm-network", "version": 1, "nodes": nodes,
                       "vessels": vessels, "inlet": "in", "outlets": [*names, "end"]})


CASES = [random_tree(s) for s in range(60)] + [faulty_comb(n, s) for n, s in
                                                ((10, 0), (10, 3), (15, 0), (15, 5), (20, 2))]


def _both(text: str, monkeypatch) -> tuple[list[str], list[str]]:
    indexed = validate_network(text).problems
    with monkeypatch.context() as m:
        m.setattr(vessels_module, "_collect_cap_problems", brute_collect)
        brute = validate_network(text).problems
    return indexed, brute


def _strict(text: str) -> str:
    try:
        parse_network(text)
    except NetworkError as e:
        return str(e)
    return "valid"


def test_collected_problems_are_the_brute_force_ones(monkeypatch):
    kinds = {"not on the wall": 0, "blocked": 0, "merge:": 0, "valid": 0}
    for text in CASES:
        indexed, brute = _both(text, monkeypatch)
        assert indexed == brute
        for kind in kinds:
            kinds[kind] += sum(kind in p for p in brute)
        kinds["valid"] += not brute
    # the cases exercise every cap problem, and valid networks too
    assert all(kinds.values()), kinds


def test_strict_loading_stops_at_the_brute_force_problem(monkeypatch):
    indexed = [_strict(t) for t in CASES]
    with monkeypatch.context() as m:
        m.setattr(vessels_module, "check_caps", brute_check_caps)
        brute = [_strict(t) for t in CASES]
    assert indexed == brute
    assert len(set(brute)) > 10  # many different outcomes, not one message for all


@pytest.mark.parametrize("seed", range(3))
def test_end_caps_match_end_cap_one_by_one(seed):
    text = random_tree(seed)
    doc = json.loads(text)
    network = validate_network(text)
    ends = tuple((o, o) for o in doc["outlets"])
    one_by_one = tuple(end_cap(o, o, network.nodes, network.vessels, network.end_widths)
                       for o, _ in ends)
    assert end_caps(ends, network.nodes, network.vessels, network.end_widths) == one_by_one
