"""Williams squares (balanced Latin squares) and the other orders of a study's conditions."""

from __future__ import annotations

from collections import Counter

import pytest

from swarmcli.errors import ParameterError
from swarmcli.study.counterbalance import latin, order_for, williams


@pytest.mark.parametrize("n", range(2, 9))
def test_williams_square_is_balanced(n):
    rows = williams(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for position in range(n):  # each condition equally often in each position
        assert Counter(row[position] for row in rows) == {c: len(rows) // n for c in range(n)}
    pairs = Counter((a, b) for row in rows for a, b in zip(row, row[1:], strict=False))
    expected = 1 if n % 2 == 0 else 2  # the doubled square of an odd n: each pair twice
    assert set(pairs) == {(a, b) for a in range(n) for b in range(n) if a != b}
    assert set(pairs.values()) == {expected}


@pytest.mark.parametrize("n", [3, 5, 7])
def test_one_square_of_an_odd_number_is_not_balanced(n):
    """Why the square is doubled: its first n rows alone miss some ordered pairs."""
    rows = williams(n)[:n]
    pairs = Counter((a, b) for row in rows for a, b in zip(row, row[1:], strict=False))
    assert len(set(pairs.values())) > 1 or len(pairs) < n * (n - 1)


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_participants_beyond_the_square_cycle_through_it(n):
    rows = williams(n)
    for k in range(3 * len(rows)):
        assert order_for("williams", n, k) == rows[k % len(rows)]


def test_latin_random_and_fixed_orders():
    assert latin(3) == [[0, 1, 2], [1, 2, 0], [2, 0, 1]]
    assert order_for("latin", 3, 4) == [1, 2, 0]
    assert order_for("fixed", 4, 9) == [0, 1, 2, 3]
    a = order_for("random", 6, 0, seed=7)
    assert sorted(a) == list(range(6))
    assert a == order_for("random", 6, 0, seed=7)  # seeded: repeatable
    orders = {tuple(order_for("random", 6, k, seed=7)) for k in range(20)}
    assert len(orders) > 10  # participants get different orders
    with pytest.raises(ParameterError, match="allowed: williams"):
        order_for("balanced", 3, 0)
