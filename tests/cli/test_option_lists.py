"""Options of several names take them repeated, as comma lists, or both, on every command."""

from pbmsim.cli.option_lists import names_given


def test_names_are_split_at_commas_kept_in_order_and_each_given_once():
    assert names_given(["rk4,verlet", " dop853 ", "rk4", ""]) == ["rk4", "verlet", "dop853"]
    assert names_given(None) == []
