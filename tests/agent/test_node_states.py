"""The node's check of the robot ahead's states (no network): a state speaks only for the robot of its
key, and only the robot ahead's is used; anything else is dropped and counted."""

from __future__ import annotations

from collections import deque

import pytest

from convoy.agent.node import AgentNode
from convoy.config import load_robot
from convoy.membership import Member
from convoy.transport import NetworkOptions
from convoy.types import Command
from convoy.wire import State, encode, keys
from tests.conftest import ROOT


class Script:
    """A scripted inbox of ``(key, payload)``, read the way the node reads its PayloadInbox."""

    def __init__(self, *items: tuple[str, bytes]) -> None:
        self.items = deque(items)

    def try_recv(self):
        return self.items.popleft() if self.items else None


def state(sender: str, forward: float = 0.4) -> bytes:
    return encode(State(sender=sender, seq=1, t=1.0, rank=0, mode="leading", command=Command(forward=forward)))


@pytest.mark.parametrize(
    ("key_robot", "topic", "sender", "accepted"),
    [
        ("aqua-0", "state", "aqua-0", True),
        ("aqua-0", "state", "aqua-3", False),  # on the key of the robot ahead, claiming someone else
        ("aqua-3", "state", "aqua-0", False),  # on another robot's key, claiming to be the robot ahead
        ("aqua-3", "state", "aqua-3", False),  # a robot that is not ahead
        ("aqua-0", "telemetry", "aqua-0", False),
    ],
)
def test_only_the_robot_aheads_own_states_are_used(key_robot: str, topic: str, sender: str, accepted: bool) -> None:
    node = AgentNode(load_robot(ROOT / "robots" / "aqua-1.toml"), NetworkOptions(fleet="f1"))
    node.predecessor = Member(0, "aqua-0")
    key = f"{keys.fleet_prefix('f1')}/robot/{key_robot}/{topic}"
    node._drain_ahead(Script((key, state(sender))))
    assert (node.ahead is not None) is accepted
    assert node.counters.received.get("state", 0) == int(accepted)
    assert node.counters.invalid.get("state", 0) == int(not accepted)
    if accepted:
        assert node.ahead.forward == pytest.approx(0.4)
