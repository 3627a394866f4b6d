"""A participant's sequence: practice first, blocks by condition or by repetition."""

from __future__ import annotations

import tomllib
from pathlib import Path

from swarmcli.study.plan import blocks, sequence
from swarmcli.study.protocol import parse_protocol
from swarmcli.study.template import template


def protocol(*changes: tuple[str, str]):
    text = template("plan")
    for old, new in changes:
        assert old in text
        text = text.replace(old, new)
    return parse_protocol(tomllib.loads(text), Path("/nowhere/protocol.toml"))


def test_the_template_parses_and_plans_practice_then_blocks_by_condition():
    p = protocol()
    assert [c.name for c in p.conditions] == ["low", "medium", "high"]
    assert p.condition("high").options["gradient-limit"] == 1000
    assert p.condition("high").options["network"] == "tree5"  # [trial]'s options shared
    assert p.questionnaires == ("nasa-tlx", "likert") and p.rest_s == 30
    plan = sequence(p, 1)  # the second participant: Williams row 1 = medium, high, low
    assert [(t.block, t.condition, t.repetition, t.practice) for t in plan] == [
        (0, "medium", 1, True), (0, "medium", 2, True),
        (1, "medium", 1, False), (1, "medium", 2, False), (2, "high", 1, False),
        (2, "high", 2, False), (3, "low", 1, False), (3, "low", 2, False)]
    assert [t.order for t in plan] == list(range(1, 9)) and blocks(plan) == [1, 2, 3]


def test_blocks_by_repetition_and_a_named_practice_condition():
    p = protocol(('blocking = "condition"', 'blocking = "repetition"'),
                 ('# condition = "medium"', 'condition = "high"'))
    plan = sequence(p, 0)
    assert [(t.block, t.condition) for t in plan] == [
        (0, "high"), (0, "high"), (1, "low"), (1, "medium"), (1, "high"), (2, "low"),
        (2, "medium"), (2, "high")]
