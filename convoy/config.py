"""Robot and topology configuration: TOML files into frozen, validated dataclasses.

``robots/<id>.toml`` describes one robot (id, rank, role and the sections ``camera``, ``detector``,
``tracker``, ``servo``, ``body``); ``topology/<name>.toml`` a convoy (its fleet name, its robots in
order, the network shape and, optionally, the simulated world). ``--set section.key=value``
overrides any value before validation. Every problem is a :class:`~convoy.settings.ConfigError`
with one line that names the file, the key, the value and what is allowed; the CLI turns it into
exit code 2.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from convoy.control.settings import ServoSettings
from convoy.perception.settings import DetectorSettings, TrackerSettings
from convoy.settings import ConfigError, apply_overrides, build, setting
from convoy.sim.settings import BodySettings, CameraSettings, SimulationSettings
from convoy.transport.settings import NetworkSettings
from convoy.wire.keys import check_name


@dataclass(frozen=True)
class RobotConfig:
    """One robot: identity and the settings of every component of its agent."""

    id: str = setting()
    rank: int = setting(ge=0, le=999_999, doc="position in the convoy; 0 is the head")
    role: str = setting("follower", choices=("leader", "follower"))
    camera: CameraSettings = setting(CameraSettings())
    detector: DetectorSettings = setting(DetectorSettings())
    tracker: TrackerSettings = setting(TrackerSettings())
    servo: ServoSettings = setting(ServoSettings())
    body: BodySettings = setting(BodySettings())

    def __post_init__(self) -> None:
        try:
            check_name("robot", self.id)
        except ValueError as exc:
            raise ValueError(f"id: {exc}") from None


@dataclass(frozen=True)
class TopologyFile:
    """The raw shape of a topology TOML (robots still by reference)."""

    name: str = setting()
    robots: tuple[str, ...] = setting(doc="robot ids (robots/<id>.toml next to topology/) or paths to .toml files")
    fleet: str = setting("", doc="fleet name; default: the topology name")
    network: NetworkSettings = setting(NetworkSettings())
    simulation: SimulationSettings | None = setting(None)
    shore: bool = setting(False, doc="convoy launch also starts a shore dashboard")


@dataclass(frozen=True)
class Topology:
    """A convoy: its robots ordered by rank, its network and its simulated world (if any)."""

    name: str
    fleet: str
    robots: tuple[RobotConfig, ...]
    robot_files: tuple[Path, ...]
    network: NetworkSettings
    simulation: SimulationSettings | None
    shore: bool
    source: Path

    def robot(self, robot_id: str) -> RobotConfig:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise ConfigError(f"{self.source}: no robot {robot_id!r}; robots: {', '.join(r.id for r in self.robots)}")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing or unparsable file is a ConfigError naming it."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None


def load_robot(path: str | Path, overrides: Sequence[str] = ()) -> RobotConfig:
    """Load and validate ``robots/<id>.toml``; ``overrides`` are ``section.key=value`` strings."""
    raw = apply_overrides(read_toml(path), overrides)
    return build(RobotConfig, raw, source=str(path))


def _robot_path(topology_path: Path, ref: str) -> Path:
    if ref.endswith(".toml"):
        p = Path(ref)
        return p if p.is_absolute() else (topology_path.parent / p)
    return topology_path.parent.parent / "robots" / f"{ref}.toml"


def robot_overrides_for(robot_id: str, overrides: Sequence[str]) -> list[str]:
    """The ``section.key=value`` overrides of one robot among a topology's ``<robot-id>.…`` and ``robots.…`` ones."""
    out = []
    for text in overrides:
        key, _, value = text.partition("=")
        head, _, rest = key.strip().partition(".")
        if head in (robot_id, "robots") and rest:
            out.append(f"{rest}={value}")
    return out


def load_topology(path: str | Path, overrides: Sequence[str] = ()) -> Topology:
    """Load a topology and every robot it names, and check the convoy as a whole.

    Overrides whose first part is ``network``, ``simulation``, ``name``, ``fleet`` or ``shore`` go to the
    topology; ``<robot-id>.section.key=value`` goes to one robot and ``robots.section.key=value`` to all.
    """
    p = Path(path)
    topo_overrides, robot_overrides = [], []
    for text in overrides:
        key = text.split("=", 1)[0]
        to_robot = "." in key and key.split(".", 1)[0].strip() not in ("network", "simulation")
        (robot_overrides if to_robot else topo_overrides).append(text)
    raw = apply_overrides(read_toml(p), topo_overrides)
    spec = build(TopologyFile, raw, source=str(p))
    fleet = spec.fleet or spec.name
    try:
        check_name("fleet", fleet)
    except ValueError as exc:
        raise ConfigError(f"{p}: fleet {exc}") from None
    if not spec.robots:
        raise ConfigError(f"{p}: robots must list at least one robot, got []")
    robots, files = [], []
    for ref in spec.robots:
        rp = _robot_path(p, ref)
        robots.append(load_robot(rp, robot_overrides_for(Path(ref).stem, robot_overrides)))
        files.append(rp)
    seen: dict[int, str] = {}
    ids: set[str] = set()
    for r, rp in zip(robots, files, strict=False):
        if r.rank in seen:
            raise ConfigError(f"{rp}: rank {r.rank} clashes with robot {seen[r.rank]} (ranks must be unique in {p})")
        if r.id in ids:
            raise ConfigError(f"{rp}: id {r.id!r} appears twice in {p}")
        seen[r.rank] = r.id
        ids.add(r.id)
    if sorted(robots, key=lambda r: r.rank) != robots:
        raise ConfigError(
            f"{p}: robots must be listed head first in rank order, got {list(spec.robots)} "
            f"with ranks {[r.rank for r in robots]}"
        )
    if robots[0].role != "leader" and spec.simulation is not None:
        raise ConfigError(
            f'{files[0]}: the head of a simulated convoy must have role = "leader", got {robots[0].role!r}'
        )
    return Topology(
        name=spec.name,
        fleet=fleet,
        robots=tuple(robots),
        robot_files=tuple(files),
        network=spec.network,
        simulation=spec.simulation,
        shore=spec.shore,
        source=p,
    )
