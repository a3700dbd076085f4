"""Key expressions of the wire contract (DESIGN §3), built and parsed in one place.

``convoy/<fleet>/alive/<rank>/<robot>`` (liveliness), ``convoy/<fleet>/robot/<robot>/<topic>`` with topic
in state, telemetry, camera, cmd, and ``convoy/<fleet>/sim/truth``. Fleet and robot names are one key
chunk each: letters, digits, ``-`` and ``_``, at most 64 characters, so they can never inject
wildcards or extra chunks.
"""

from __future__ import annotations

import re

from convoy.vocab import NAME_RE as _NAME
from convoy.vocab import check_name

__all__ = ["check_name"]


ROOT = "convoy"
TOPICS = ("state", "telemetry", "camera", "cmd")


def fleet_prefix(fleet: str) -> str:
    return f"{ROOT}/{check_name('fleet', fleet)}"


def alive(fleet: str, rank: int, robot: str) -> str:
    if not isinstance(rank, int) or rank < 0:
        raise ValueError(f"rank must be an integer ≥ 0, got {rank!r}")
    return f"{fleet_prefix(fleet)}/alive/{rank}/{check_name('robot', robot)}"


def alive_all(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/alive/*/*"


_RANK = re.compile(r"^(0|[1-9][0-9]{0,5})\Z")


def parse_alive(fleet: str, key: str) -> tuple[int, str] | None:
    """(rank, robot) of a canonical liveliness key of this fleet, or None if the key is not one.

    Canonical is exactly what :func:`alive` writes: the rank in decimal without leading zeros or
    signs (``alive/01/aqua-1`` and ``alive/000001/aqua-1`` are not aliases of ``alive/1/aqua-1``),
    and a robot id that passes the name rule.
    """
    parts = str(key).split("/")
    if len(parts) != 5 or parts[:3] != [ROOT, fleet, "alive"]:
        return None
    rank, robot = parts[3], parts[4]
    if not _RANK.match(rank) or not _NAME.match(robot):
        return None
    return int(rank), robot


def robot_topic(fleet: str, robot: str, topic: str) -> str:
    if topic not in TOPICS:
        raise ValueError(f"topic must be one of {', '.join(TOPICS)}, got {topic!r}")
    return f"{fleet_prefix(fleet)}/robot/{check_name('robot', robot)}/{topic}"


def all_robots(fleet: str, topic: str) -> str:
    if topic not in TOPICS:
        raise ValueError(f"topic must be one of {', '.join(TOPICS)}, got {topic!r}")
    return f"{fleet_prefix(fleet)}/robot/*/{topic}"


def parse_robot_topic(fleet: str, key: str) -> tuple[str, str] | None:
    """(robot, topic) of a per-robot key of this fleet, or None."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[:3] != [ROOT, fleet, "robot"] or parts[4] not in TOPICS or not _NAME.match(parts[3]):
        return None
    return parts[3], parts[4]


def truth(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/sim/truth"


def everything(fleet: str) -> str:
    return f"{fleet_prefix(fleet)}/**"
