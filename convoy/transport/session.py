"""Zenoh sessions for the network shapes of DESIGN §4, and the flags every networked command shares.

Every networked subcommand takes ``--fleet NAME``, ``--connect ENDPOINT`` (repeatable), ``--listen
ENDPOINT``, ``--mode peer|client|router``, ``--zenoh-config FILE`` and ``--cfg KEY:JSON5`` (repeatable,
applied last). With no network flags a session is a loopback peer that finds the others of its fleet
by multicast scouting on a port derived from the fleet name, so processes on one machine need no
other set-up and two fleets never meet. Always: link lease 1 s (a frozen robot is noticed within
about a second), fast connect retry (100 → 500 ms), shared memory off (a killed process leaks its
segments), and sessions closed on every path (``with open_session(...)``).

``--secure DIR`` (commands that have an identity in a fleet) makes the node's own config from a
``convoy fleet init`` folder the base instead (:mod:`convoy.transport.identity`,
:mod:`convoy.transport.security`): TLS links only, with mutual authentication and access control;
the folder gives the fleet name, lease and debounce, and flags still apply on top (``tls/`` only).
"""

from __future__ import annotations

import argparse
import json
import re
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from convoy.settings import ConfigError
from convoy.transport.identity import NodeIdentity, load_identity
from convoy.wire.keys import check_name
from convoy.wire.messages import MAX_PAYLOAD

if TYPE_CHECKING:  # zenoh is imported lazily so that `convoy --help` stays instant
    import zenoh

MODES = ("peer", "client", "router")
MAX_MESSAGE_SIZE = MAX_PAYLOAD + 64 * 1024
"""``transport/link/rx/max_message_size`` of every session: the largest payload the wire contract
accepts plus room for Zenoh's headers. Zenoh's default (1 GiB) would let one sample allocate that much."""
DEFAULT_LEASE_MS = 1000
DEBOUNCE_FRACTION = 0.5
"""Default debounce of the roster as a fraction of the lease (see ``NetworkOptions.debounce_s``)."""
LEASE_RANGE_MS = (100, 60000)  # as ``network.lease_ms`` allows
KEEP_ALIVE_RANGE = (1, 100)


@dataclass(frozen=True)
class NetworkOptions:
    """Where a session listens, whom it connects to and in which Zenoh mode."""

    fleet: str
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str | None = None
    zenoh_config: Path | None = None
    cfg: tuple[str, ...] = ()
    lease_ms: int = DEFAULT_LEASE_MS
    debounce_ms: int | None = None
    identity: NodeIdentity | None = None
    """``--secure DIR``: this node's identity in a secured fleet; its Zenoh config is the base."""

    @property
    def debounce_s(self) -> float:
        """How long a robot's token must be gone before it leaves a roster (default: half the lease)."""
        ms = self.lease_ms * DEBOUNCE_FRACTION if self.debounce_ms is None else self.debounce_ms
        return ms / 1000.0

    @property
    def is_default(self) -> bool:
        return not (self.connect or self.listen or self.mode or self.zenoh_config or self.identity)


def multicast_port(fleet: str) -> int:
    """The UDP port of a fleet's multicast scouting: stable, and different for different fleets."""
    return 20000 + zlib.crc32(fleet.encode()) % 20000


def add_network_arguments(parser: argparse.ArgumentParser, fleet_required: bool = False) -> None:
    g = parser.add_argument_group("network")
    g.add_argument("--fleet", required=fleet_required, help="convoy (fleet) name; keys are convoy/<fleet>/...")
    g.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447 (repeatable)"
    )
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7501")
    g.add_argument("--mode", choices=MODES, help="Zenoh session mode (default peer)")
    g.add_argument("--zenoh-config", type=Path, metavar="FILE", help="a Zenoh JSON5 config file, flags applied on top")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:JSON5", help="any Zenoh config key (repeatable)")
    g.add_argument(
        "--debounce-ms",
        type=int,
        default=None,
        metavar="MS",
        help="a robot leaves the roster after its token is gone this long (default: half the lease)",
    )


def add_secure_argument(parser: argparse.ArgumentParser) -> None:
    """``--secure DIR``: join a secured fleet with this node's files from a ``convoy fleet init`` folder."""
    parser.add_argument(
        "--secure",
        type=Path,
        metavar="DIR",
        help="a fleet folder from `convoy fleet init`: mutual TLS and access control with this node's key",
    )


def options_from_args(args: argparse.Namespace, fleet: str | None = None, node: str | None = None) -> NetworkOptions:
    """The network options the flags give; ``node``: this process's name in a secured fleet (a robot's
    id, ``shore``, ``world``), whose identity ``--secure DIR`` loads and checks (fleet name, lease and
    debounce default to the fleet folder's)."""
    identity = None
    if getattr(args, "secure", None) is not None:
        if node is None:
            raise ConfigError("--secure: this command has no identity in a secured fleet")
        identity = load_identity(args.secure, node)
        if args.fleet and args.fleet != identity.fleet:
            raise ConfigError(f"--fleet {args.fleet}: {args.secure} is the fleet {identity.fleet!r}")
        if args.zenoh_config is not None:
            raise ConfigError(f"--zenoh-config: not with --secure (the node's config is {identity.config})")
        for flag, endpoints in (("--connect", args.connect), ("--listen", args.listen)):
            for e in endpoints:
                if not str(e).startswith("tls/"):
                    raise ConfigError(f"{flag} {e}: a secured fleet links only over TLS (tls/HOST:PORT)")
        fleet = identity.fleet
    name = args.fleet or fleet
    if not name:
        raise ConfigError("--fleet: a fleet name is required")
    try:
        check_name("fleet", name)
    except ValueError as exc:
        raise ConfigError(f"--fleet: {exc}") from None
    if args.zenoh_config is not None and not args.zenoh_config.is_file():
        raise ConfigError(f"--zenoh-config: {args.zenoh_config}: no such file")
    for item in args.cfg:
        if ":" not in item:
            raise ConfigError(f"--cfg {item!r}: expected KEY:JSON5 value, e.g. transport/link/tx/lease:2000")
    default_lease = identity.lease_ms if identity else DEFAULT_LEASE_MS
    lease_ms = _cfg_int(args.cfg, "transport/link/tx/lease", LEASE_RANGE_MS, default_lease)
    _cfg_int(args.cfg, "transport/link/tx/keep_alive", KEEP_ALIVE_RANGE, 4)
    debounce_ms = getattr(args, "debounce_ms", None)
    if debounce_ms is None and identity is not None:
        debounce_ms = identity.debounce_ms
    if debounce_ms is not None and not 0 <= debounce_ms <= LEASE_RANGE_MS[1]:
        raise ConfigError(f"--debounce-ms must be in [0, {LEASE_RANGE_MS[1]}], got {debounce_ms}")
    return NetworkOptions(
        fleet=name,
        connect=tuple(args.connect),
        listen=tuple(args.listen),
        mode=args.mode,
        zenoh_config=args.zenoh_config,
        cfg=tuple(args.cfg),
        lease_ms=lease_ms,
        debounce_ms=debounce_ms,
        identity=identity,
    )


def _cfg_int(cfg: tuple[str, ...] | list[str], key: str, allowed: tuple[int, int], default: int) -> int:
    """The value a ``--cfg KEY:VALUE`` gives ``key`` (the last one wins), checked like a setting."""
    value = default
    for item in cfg:
        k, _, raw = item.partition(":")
        if k.strip().strip("/") != key:
            continue
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        if isinstance(value, bool) or not isinstance(value, int) or not allowed[0] <= value <= allowed[1]:
            raise ConfigError(
                f"--cfg {key}: must be an integer in [{allowed[0]}, {allowed[1]}], got {raw.strip()[:40]!r}"
            )
    return value


def _zenoh_config_error(path: Path | None, exc: Exception) -> ConfigError:
    """One line for a Zenoh config file that does not parse (Zenoh's own message spans several)."""
    text = str(exc)
    where = re.search(r"-->\s*(\d+):(\d+)", text)
    what = re.search(r"=\s*(.+?)(?:\s+at\s+/\S+)?\.?\s*$", text)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    detail = what.group(1) if what else (lines[0] if lines else type(exc).__name__)
    pos = f"line {where.group(1)}, column {where.group(2)}: " if where else ""
    return ConfigError(f"--zenoh-config {path}: not a valid Zenoh config: {pos}{detail[:200]}")


def as_flags(opts: NetworkOptions) -> list[str]:
    """The command-line flags that reproduce ``opts`` (the launcher passes them to child processes)."""
    out = ["--fleet", opts.fleet]
    if opts.identity is not None:
        out += ["--secure", str(opts.identity.dir)]
    if opts.lease_ms != DEFAULT_LEASE_MS and not any(c.startswith("transport/link/tx/lease:") for c in opts.cfg):
        out += ["--cfg", f"transport/link/tx/lease:{opts.lease_ms}"]
    if opts.debounce_ms is not None:
        out += ["--debounce-ms", str(opts.debounce_ms)]
    for e in opts.connect:
        out += ["--connect", e]
    for e in opts.listen:
        out += ["--listen", e]
    if opts.mode:
        out += ["--mode", opts.mode]
    if opts.zenoh_config:
        out += ["--zenoh-config", str(opts.zenoh_config)]
    for c in opts.cfg:
        out += ["--cfg", c]
    return out


def zenoh_config(opts: NetworkOptions) -> zenoh.Config:
    """Build the Zenoh config of a session from the options (validated; errors are ConfigError)."""
    import zenoh

    source = opts.identity.config if opts.identity else opts.zenoh_config
    try:
        conf = zenoh.Config.from_file(str(source)) if source else zenoh.Config()
    except Exception as exc:
        raise _zenoh_config_error(source, exc) from None

    def put(key: str, value: object) -> None:
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise ConfigError(f"zenoh config {key} = {value!r}: {exc}") from None

    mode = opts.mode or "peer"
    if opts.identity is not None:
        mode = opts.mode or json.loads(conf.get_json("mode"))
        # The files where they are now: a fleet folder copied onto a robot still works.
        ident = opts.identity
        for key, path in (
            ("root_ca_certificate", ident.ca),
            ("listen_private_key", ident.key),
            ("listen_certificate", ident.cert),
            ("connect_private_key", ident.key),
            ("connect_certificate", ident.cert),
        ):
            put(f"transport/link/tls/{key}", str(path.resolve()))
    put("mode", mode)
    if opts.is_default:
        # Same host, no set-up: loopback listener on a free port, per-fleet multicast scouting, gossip.
        put("listen/endpoints", ["tcp/127.0.0.1:0"])
        put("scouting/multicast/enabled", True)
        put("scouting/multicast/address", f"224.0.0.224:{multicast_port(opts.fleet)}")
        put("scouting/multicast/interface", "lo")
        put("scouting/gossip/enabled", True)
    else:
        if opts.listen:
            put("listen/endpoints", list(opts.listen))
        if opts.connect:
            put("connect/endpoints", list(opts.connect))
        if not (opts.zenoh_config or opts.identity):
            put("scouting/multicast/enabled", False)
            # Routers in a mesh must reach only the links they were given; peers form a clique by gossip.
            put("scouting/gossip/enabled", mode == "peer")
    if mode == "client":
        put("connect/timeout_ms", -1)
        put("connect/exit_on_failure", False)
    put("connect/retry", {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2})
    put("transport/link/tx/lease", opts.lease_ms)
    put("transport/link/tx/keep_alive", 4)
    put("transport/shared_memory/enabled", False)
    put("transport/link/rx/max_message_size", MAX_MESSAGE_SIZE)
    for item in opts.cfg:
        key, _, value = item.partition(":")
        try:
            conf.insert_json5(key, value)
        except Exception as exc:
            raise ConfigError(f"--cfg {item!r}: {exc}") from None
    return conf


def open_session(opts: NetworkOptions) -> zenoh.Session:
    """Open a Zenoh session (use it as a context manager so it is always closed).

    A listen port already in use or an unusable endpoint is a ConfigError naming it.
    """
    import zenoh

    zenoh.init_log_from_env_or("error")
    conf = zenoh_config(opts)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        where = ", ".join(opts.listen or opts.connect) or "the default loopback peer"
        raise ConfigError(f"cannot open a Zenoh session on {where}: {exc}") from None


def robot_network(
    shape: str,
    fleet: str,
    index: int,
    *,
    host: str,
    base_port: int,
    hub: str,
    lease_ms: int,
    debounce_ms: int | None = None,
) -> NetworkOptions:
    """The options of robot number ``index`` (0 = head) of a convoy in the given network shape."""
    opts = NetworkOptions(fleet=fleet, lease_ms=lease_ms, debounce_ms=debounce_ms)
    if shape == "local":
        return opts
    if shape == "mesh":
        connect = (f"tcp/{host}:{base_port + index - 1}",) if index > 0 else ()
        return replace(opts, mode="router", listen=(f"tcp/{host}:{base_port + index}",), connect=connect)
    if shape == "hub":
        return replace(opts, mode="client", connect=(hub,))
    raise ConfigError(f"network.shape must be local, mesh or hub, got {shape!r}")


def shore_network(
    shape: str, fleet: str, *, host: str, base_port: int, hub: str, lease_ms: int, debounce_ms: int | None = None
) -> NetworkOptions:
    """Where the shore station links: any peer (local), the head robot only (mesh), the hub (hub)."""
    opts = NetworkOptions(fleet=fleet, lease_ms=lease_ms, debounce_ms=debounce_ms)
    if shape == "local":
        return opts
    if shape == "mesh":
        return replace(opts, mode="client", connect=(f"tcp/{host}:{base_port}",))
    if shape == "hub":
        return replace(opts, mode="client", connect=(hub,))
    raise ConfigError(f"network.shape must be local, mesh or hub, got {shape!r}")


BODY_SIDES = ("robot", "world")


def body_network(fleet: str, endpoint: str, side: str, *, lease_ms: int = DEFAULT_LEASE_MS) -> NetworkOptions:
    """The session of a robot's *body link*: camera frames in, commands out, apart from the fleet link.

    On a real robot the camera and thrusters are on board; in the simulation the world plays every
    body, so each robot reaches it over its own direct link: ``side="robot"`` connects to
    ``endpoint``, ``side="world"`` listens there. Both are peers with gossip and scouting off, so a
    body link is one point-to-point link that never reaches, nor is reached through, the fleet's
    network: cutting a robot's fleet link leaves it its eyes and thrusters.
    """
    if side not in BODY_SIDES:
        raise ValueError(f"side must be one of {BODY_SIDES}, got {side!r}")
    opts = NetworkOptions(fleet=fleet, mode="peer", lease_ms=lease_ms, cfg=("scouting/gossip/enabled:false",))
    if side == "robot":
        return replace(opts, connect=(endpoint,), cfg=(*opts.cfg, "listen/endpoints:[]"))
    return replace(opts, listen=(endpoint,))
