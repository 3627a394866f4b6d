"""A participant's sequence of trials: practice first, then the blocks in the order the
protocol's counterbalancing gives that participant."""

from __future__ import annotations

from dataclasses import dataclass

from swarmcli.study.counterbalance import order_for
from swarmcli.study.protocol import Protocol


@dataclass(frozen=True)
class PlannedTrial:
    order: int  # 1, 2, ...: its place in the participant's sequence, practice included
    block: int  # 0: practice; 1, 2, ...: the blocks
    condition: str
    repetition: int  # 1, 2, ... within its condition (practice: within the practice)
    practice: bool = False


def condition_order(protocol: Protocol, number: int) -> list[str]:
    """The conditions in participant ``number``'s order (0-based: the order they joined)."""
    names = [c.name for c in protocol.conditions]
    return [names[i] for i in order_for(protocol.counterbalance, len(names), number,
                                        protocol.seed)]


def sequence(protocol: Protocol, number: int) -> list[PlannedTrial]:
    """Every trial participant ``number`` does, in order."""
    names = condition_order(protocol, number)
    out: list[PlannedTrial] = []

    def add(block: int, condition: str, repetition: int, practice: bool = False) -> None:
        out.append(PlannedTrial(len(out) + 1, block, condition, repetition, practice))

    for r in range(1, protocol.practice_trials + 1):
        add(0, protocol.practice_condition or names[0], r, practice=True)
    if protocol.blocking == "condition":
        for block, name in enumerate(names, 1):
            for r in range(1, protocol.repetitions + 1):
                add(block, name, r)
    else:
        for r in range(1, protocol.repetitions + 1):
            for name in names:
                add(r, name, r)
    return out


def blocks(plan: list[PlannedTrial]) -> list[int]:
    """The blocks (after practice) of a sequence, in order."""
    return list(dict.fromkeys(t.block for t in plan if t.block > 0))
