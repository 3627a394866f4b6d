"""Orders of a study's conditions per participant: Williams squares, Latin squares, seeded
random orders and the fixed order.

A Williams square (Williams 1949) is a Latin square in which every condition follows every
other exactly once (first-order carry-over balanced). For an even number n of conditions one
n x n square does it; for an odd n no single square can, so the square is doubled: the n rows
and their mirror images (2n rows), in which every ordered pair of neighbours occurs twice.
Participant k (0-based, in the order they joined the study) takes row k mod rows: participants
beyond the square's size cycle through it.
"""

from __future__ import annotations

import numpy as np

from swarmcli.errors import ParameterError

METHODS = ("williams", "latin", "random", "fixed")
RANDOM_STREAM = 0x5354  # keeps the order draws apart from any other use of the study's seed


def williams(n: int) -> list[list[int]]:
    """The rows of a Williams square of n conditions (0 .. n-1): n rows for an even n, 2n
    (the square and its mirror) for an odd n."""
    if n < 1:
        raise ParameterError(f"a Williams square of {n} conditions; allowed: at least 1")
    # the first row: 0, 1, n-1, 2, n-2, ... (the classic zig-zag); row i adds i mod n
    first, low, high = [0], 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    rows = [[(c + i) % n for c in first] for i in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


def latin(n: int) -> list[list[int]]:
    """The rows of the cyclic Latin square of n conditions: each once per position (no
    carry-over balance)."""
    return [[(i + j) % n for j in range(n)] for i in range(n)]


def order_for(method: str, n: int, participant: int, seed: int = 0) -> list[int]:
    """The order of n conditions for participant number ``participant`` (0-based)."""
    if method == "williams":
        rows = williams(n)
        return rows[participant % len(rows)]
    if method == "latin":
        rows = latin(n)
        return rows[participant % len(rows)]
    if method == "random":
        rng = np.random.default_rng([int(seed), RANDOM_STREAM, int(participant)])
        return [int(i) for i in rng.permutation(n)]
    if method == "fixed":
        return list(range(n))
    raise ParameterError(f"counterbalance {method!r}; allowed: {', '.join(METHODS)}")
