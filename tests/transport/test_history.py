"""The pieces of convoy/transport/history.py and of the body link that need no network."""

from __future__ import annotations

import pytest

from convoy.transport import body_network, zenoh_config
from convoy.transport.history import MissCounter, cache_samples


def test_cache_samples_covers_the_history() -> None:
    assert cache_samples(60.0, 10.0) == 600
    assert cache_samples(60.0, 15.0) == 900
    assert cache_samples(0.01, 10.0) == 1
    for bad in ((0.0, 10.0), (60.0, 0.0), (float("nan"), 10.0), (60.0, float("inf"))):
        with pytest.raises(ValueError, match="finite and > 0"):
            cache_samples(*bad)


class _Miss:
    def __init__(self, source: str, nb: int) -> None:
        self.source, self.nb = source, nb


def test_misses_are_attributed_to_what_their_source_published() -> None:
    counter = MissCounter()
    counter.seen("zid1/6", ("aqua-1", "state"))
    counter.on_miss(_Miss("zid1/6", 40))
    counter.on_miss(_Miss("zid9/1", 2))
    assert counter.drain() == [(("aqua-1", "state"), 40), (None, 2)]
    assert counter.drain() == []


@pytest.mark.parametrize("side", ["robot", "world"])
def test_a_body_link_is_one_direct_link_with_no_gossip_or_scouting(side: str) -> None:
    opts = body_network("f", "tcp/127.0.0.1:7449", side)
    conf = zenoh_config(opts)
    assert conf.get_json("mode") == '"peer"'
    assert conf.get_json("scouting/gossip/enabled") == "false"
    assert conf.get_json("scouting/multicast/enabled") == "false"
    if side == "robot":
        assert conf.get_json("connect/endpoints") == '["tcp/127.0.0.1:7449"]'
        assert conf.get_json("listen/endpoints") == "[]"
    else:
        assert conf.get_json("listen/endpoints") == '["tcp/127.0.0.1:7449"]'
    with pytest.raises(ValueError, match="side must be one of"):
        body_network("f", "tcp/127.0.0.1:7449", "shore")
