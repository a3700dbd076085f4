from __future__ import annotations

from dataclasses import dataclass

import pytest

from convoy.settings import ConfigError, build, setting


@dataclass(frozen=True)
class Pair:
    span: tuple[int, float] = setting((1, 2.0))
    sizes: tuple[float, ...] = setting((1.0,))


def test_a_fixed_length_tuple_is_checked_item_by_item() -> None:
    built = build(Pair, {"span": [3, 4], "sizes": [1, 2, 3]})
    assert built.span == (3, 4.0) and isinstance(built.span[1], float)
    assert built.sizes == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"span": [3]}, "x.toml: span must have 2 items, got 1"),
        ({"span": [3.5, 4]}, "x.toml: span[0] must be an integer, got 3.5"),
        ({"span": [3, "far"]}, "x.toml: span[1] must be a number, got 'far'"),
        ({"sizes": 2}, "x.toml: sizes must be a list, got 2"),
    ],
)
def test_a_bad_tuple_names_the_item(table: dict, message: str) -> None:
    with pytest.raises(ConfigError) as caught:
        build(Pair, table, source="x.toml")
    assert str(caught.value) == message
