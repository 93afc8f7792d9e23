"""Selectors name particles and group members, never global indices."""

from __future__ import annotations

import numpy as np
import pytest

from pbmsim.scene.selectors import Group, Names, SelectorError, resolve, resolve_one

NAMES = Names(
    index={"bob": 0, **{f"rope[{i}]": 1 + i for i in range(5)}, **{f"cloth[{i},{j}]": 6 + 3 * i + j for i in range(2) for j in range(3)}},
    groups={"rope": Group(1, (5,)), "cloth": Group(6, (2, 3))},
)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("bob", [0]),
        ("rope[0]", [1]),
        ("rope[-1]", [5]),
        ("rope", [1, 2, 3, 4, 5]),
        ("rope[*]", [1, 2, 3, 4, 5]),
        ("rope[1:3]", [2, 3]),
        ("rope[:-3]", [1, 2]),
        ("cloth[1,2]", [11]),
        ("cloth[0,*]", [6, 7, 8]),
        ("cloth[*,-1]", [8, 11]),
        ("cloth[*]", [6, 7, 8, 9, 10, 11]),
        ("*", list(range(12))),
    ],
)
def test_selectors_resolve_to_the_documented_particles(text, expected):
    np.testing.assert_array_equal(resolve(text, NAMES), expected)


@pytest.mark.parametrize(
    "text, message",
    [
        ("rop[0]", "unknown particle or group 'rop' (did you mean 'rope'?)"),
        ("rope[5]", "index 5 in 'rope[5]' is out of range: valid are 0 … 4 (or -5 … -1)"),
        ("cloth[1]", "'cloth' has 2 indexes (shape 2x3); write cloth[i,j]"),
        ("bob[0]", "'bob' is a single particle, not a group; write 'bob' without [ ]"),
        ("rope[a]", "'a' in 'rope[a]' is not an index: write an integer, a slice i:j or *"),
        ("rope[3:1]", "the slice '3:1' in 'rope[3:1]' selects no particle"),
        ("rope[[0]]", "'rope[[0]]' is not a selector"),
    ],
)
def test_bad_selectors_say_what_to_write_instead(text, message):
    with pytest.raises(SelectorError) as caught:
        resolve(text, NAMES)
    assert str(caught.value).startswith(message)


def test_a_spring_end_must_select_exactly_one_particle():
    assert resolve_one("rope[2]", NAMES) == 3
    with pytest.raises(SelectorError, match="selects 5 particles"):
        resolve_one("rope", NAMES)
