"""A fleet no stranger can join or steer: certificates, and Zenoh configs with mTLS and access control.

:func:`init_fleet` (``convoy fleet init``) makes, in a new folder, a fleet certificate authority and
for every node a key and certificate (EC P-256; common name = the node's name; SAN ``localhost``,
``127.0.0.1`` and the topology's hosts; extended key usage serverAuth + clientAuth) and one Zenoh
config (json5) with:

- **mutual TLS only** (``transport/link/protocols: ["tls"]``, ``enable_mtls``): a process without
  a certificate of this fleet's CA gets no link at all, so it sends and sees nothing;
- **access control**, default deny, bound to the certificate's common name of each link's far end.
  What each node may do (:func:`rights`): robot X puts only on ``robot/X/**``, declares only the
  token ``alive/<its rank>/X``, and reads the tokens, every robot's state and its own camera; the
  world puts camera frames and ``sim/truth`` and reads commands; the shore reads everything and
  sends nothing; the hub router relays. Advanced pub/sub's ``…/@adv/…`` keys (which ``**`` never
  matches) are allowed beside each node's own keys.

Access control acts on a node's own links, so the rules a node holds for a link are those of every
node whose traffic can reach it through that link (:func:`reach`): in the ``local`` shape (peers, a
clique: nobody relays) the far end only; in the ``hub`` shape the router checks each robot and the
robots trust the router; in the ``mesh`` shape every robot is a router that relays for the whole
chain beyond it, so a robot can only be held to what its side of the chain may send.
"""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

from convoy.settings import ConfigError
from convoy.transport.identity import CA_CERT, CA_KEY, MANIFEST, MANIFEST_VERSION, read_manifest
from convoy.transport.session import MAX_MESSAGE_SIZE, multicast_port, robot_network, shore_network
from convoy.transport.settings import NetworkSettings
from convoy.wire.keys import check_name, fleet_prefix

RESERVED = ("shore", "world", "router", "ca", "fleet")
"""Names a robot may not have: the other nodes' and the folder's own files'."""
DEFAULT_DAYS = 730
CA_DAYS = 3650
CLOCK_SKEW = timedelta(hours=1)  # certificates are valid from an hour before they were made

ASK = ("declare_subscriber", "query", "liveliness_query", "declare_liveliness_subscriber")
"""Messages that ask for data: allowed to a node on the keys it may read."""
GIVE = ("put", "delete", "reply", "declare_queryable", "liveliness_token")
"""Messages that carry data (or offer it) to a node: allowed on the keys it may read."""


@dataclass(frozen=True)
class Member:
    """A node of the fleet: a robot (its id and rank), the shore, the world or the hub router."""

    name: str
    role: str
    rank: int | None = None


@dataclass(frozen=True)
class Rights:
    """Key expressions a node may put on (``send``), declare tokens on (``tokens``) and read (``read``)."""

    send: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    read: tuple[str, ...] = ()

    def __or__(self, other: Rights) -> Rights:
        def merge(a: tuple[str, ...], b: tuple[str, ...]) -> tuple[str, ...]:
            return tuple(dict.fromkeys(a + b))

        return Rights(merge(self.send, other.send), merge(self.tokens, other.tokens), merge(self.read, other.read))


def _with_adv(*keys: str) -> tuple[str, ...]:
    """The keys and advanced pub/sub's keys under them (``**`` never matches a chunk starting with ``@``)."""
    return tuple(k for key in keys for k in (key, f"{key}/@adv/**"))


def rights(fleet: str, member: Member) -> Rights:
    """What ``member`` may do on the network, as key expressions (DESIGN §3's keys)."""
    p = fleet_prefix(fleet)
    if member.role == "robot":
        own = f"{p}/robot/{member.name}/**"
        return Rights(
            send=_with_adv(own),
            tokens=(f"{p}/alive/{member.rank}/{member.name}", f"{own}/@adv/**"),
            read=(
                f"{p}/alive/*/*",
                *_with_adv(f"{p}/robot/*/state"),
                f"{p}/robot/{member.name}/camera",
                f"{own}/@adv/**",
            ),
        )
    if member.role == "world":
        own = (f"{p}/robot/*/camera", f"{p}/sim/truth")
        adv = tuple(f"{k}/@adv/**" for k in own)  # its advanced publishers' tokens, and what they are asked
        return Rights(send=own + adv, tokens=adv, read=(*_with_adv(f"{p}/robot/*/cmd"), *adv))
    if member.role == "shore":
        # Only the tokens an advanced subscriber declares to be detected: no data, no robot's token.
        return Rights(tokens=(f"{p}/**/@adv/sub/**",), read=_with_adv(f"{p}/**"))
    if member.role == "router":
        everything = _with_adv(f"{p}/**")
        return Rights(send=everything, tokens=everything, read=everything)
    raise ValueError(f"unknown role {member.role!r}")


def members_of(robots: Sequence[tuple[str, int]], shape: str, simulated: bool) -> list[Member]:
    """The nodes of a fleet: its robots (head first), the shore, the world if simulated, the router if hub."""
    out = []
    for robot, rank in robots:
        check_name("robot", robot)
        if robot in RESERVED:
            raise ConfigError(f"robot id {robot!r} is reserved in a secured fleet (reserved: {', '.join(RESERVED)})")
        out.append(Member(robot, "robot", rank))
    out.append(Member("shore", "shore"))
    if simulated:
        out.append(Member("world", "world"))
    if shape == "hub":
        out.append(Member("router", "router"))
    return out


def links(members: Sequence[Member], shape: str) -> tuple[dict[str, set[str]], set[str]]:
    """Who links directly with whom in a shape (``convoy launch``'s wiring), and which nodes relay."""
    names = [m.name for m in members]
    robots = [m.name for m in members if m.role == "robot"]
    graph: dict[str, set[str]] = {n: set() for n in names}

    def link(a: str, b: str) -> None:
        graph[a].add(b)
        graph[b].add(a)

    if shape == "local":  # peers: a clique by multicast scouting and gossip; nobody relays (Zenoh ≥ 1.9)
        for a in names:
            for b in names:
                if a != b:
                    link(a, b)
        return graph, set()
    if shape == "hub":
        for n in names:
            if n != "router":
                link("router", n)
        return graph, {"router"}
    if shape == "mesh":  # robots are routers linked along the chain; the shore on the head, the world on all
        for a, b in zip(robots, robots[1:]):
            link(a, b)
        if "world" in graph:
            for r in robots:
                link("world", r)
        link("shore", robots[0])
        return graph, set(robots)
    raise ConfigError(f"network.shape must be local, mesh or hub, got {shape!r}")


def reach(node: str, far: str, graph: dict[str, set[str]], relays: set[str]) -> set[str]:
    """Every node whose messages can come to ``node`` over its link with ``far`` (``far`` included):
    ``far`` and, through nodes that relay, whoever they link with, never back through ``node``."""
    seen, todo = {far}, [far]
    while todo:
        n = todo.pop()
        if n not in relays:
            continue
        for m in graph[n] - seen - {node}:
            seen.add(m)
            todo.append(m)
    return seen


def access_control(fleet: str, node: str, members: Sequence[Member], shape: str) -> dict:
    """The ``access_control`` section of ``node``'s Zenoh config: default deny; per linked node (by
    certificate common name) what it may send over the link and what may be sent to it."""
    p = fleet_prefix(fleet)
    by_name = {m.name: m for m in members}
    graph, relays = links(members, shape)
    # Asking for data is not data: a node's own subscriptions and queries go out on every link
    # (under default deny a subscription not sent out is never answered).
    rules = [_allow("ask-out", ASK, "egress", _with_adv(f"{p}/**"))]
    subjects, policies = [], []
    for far in sorted(graph[node]):
        r = Rights()
        for name in sorted(reach(node, far, graph, relays)):
            r = r | rights(fleet, by_name[name])
        mine = _link_rules(far, r)
        rules += mine
        subjects.append({"id": far, "cert_common_names": [far]})
        policies.append({"id": far, "rules": [rule["id"] for rule in mine] + ["ask-out"], "subjects": [far]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _link_rules(far: str, r: Rights) -> list[dict]:
    """The rules of one link: what ``far`` (and whoever it relays) may send over it, what may go to it."""
    return [
        _allow(f"{far}-{suffix}", messages, flow, keys)
        for suffix, messages, flow, keys in (
            ("put-in", ("put", "delete", "declare_queryable"), "ingress", r.send),
            ("reply-in", ("reply",), "ingress", tuple(dict.fromkeys(r.send + r.tokens))),
            ("token-in", ("liveliness_token",), "ingress", r.tokens),
            ("ask-in", ASK, "ingress", r.read),
            ("give-out", GIVE, "egress", r.read),
        )
        if keys  # Zenoh rejects an empty list
    ]


def _allow(rule_id: str, messages: Sequence[str], flow: str, keys: Sequence[str]) -> dict:
    """One access-control rule allowing ``messages`` on ``keys`` in one direction (ingress or egress)."""
    return {"id": rule_id, "messages": list(messages), "flows": [flow], "permission": "allow", "key_exprs": list(keys)}


def _tls(endpoint: str) -> str:
    proto, sep, rest = endpoint.partition("/")
    return f"tls/{rest}" if sep and proto in ("tcp", "tls") else endpoint


def endpoint_host(endpoint: str) -> str | None:
    """The host of ``proto/HOST:PORT`` (``[v6]`` unbracketed), or None."""
    _, sep, rest = endpoint.partition("/")
    host = rest.rsplit(":", 1)[0].split("#")[0] if sep and ":" in rest else None
    return host.strip("[]") if host else None


def node_config(fleet: str, member: Member, members: Sequence[Member], net: NetworkSettings, folder: Path) -> dict:
    """The whole Zenoh config of one node: its shape's mode and endpoints over TLS, mTLS, access control."""
    robots = [m.name for m in members if m.role == "robot"]
    common = dict(host=net.host, base_port=net.base_port, hub=net.hub_endpoint, lease_ms=net.lease_ms)
    if member.role == "robot":
        opts = robot_network(net.shape, fleet, robots.index(member.name), **common)
        mode, listen, connect = opts.mode or "peer", opts.listen, opts.connect
    elif member.role == "shore":
        opts = shore_network(net.shape, fleet, **common)
        mode, listen, connect = opts.mode or "peer", opts.listen, opts.connect
    elif member.role == "router":
        mode, listen, connect = "router", (net.hub_endpoint,), ()
    elif net.shape == "mesh":  # the world stands in for each robot's own hardware: it reaches every robot
        mode, listen, connect = "peer", (), tuple(f"tcp/{net.host}:{net.base_port + i}" for i in range(len(robots)))
    elif net.shape == "hub":
        mode, listen, connect = "client", (), (net.hub_endpoint,)
    else:
        mode, listen, connect = "peer", (), ()
    conf: dict = {"mode": mode}
    if net.shape == "local":
        conf["listen"] = {"endpoints": ["tls/127.0.0.1:0"]}
        conf["scouting"] = {
            "multicast": {"enabled": True, "address": f"224.0.0.224:{multicast_port(fleet)}", "interface": "lo"},
            "gossip": {"enabled": True},
        }
    else:
        # Always explicit: a peer's default would be a plain TCP listener on every interface.
        conf["listen"] = {"endpoints": [_tls(e) for e in listen]}
        conf["scouting"] = {"multicast": {"enabled": False}, "gossip": {"enabled": mode == "peer"}}
    conf["connect"] = {"retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2}}
    if connect:
        conf["connect"]["endpoints"] = [_tls(e) for e in connect]
    if mode == "client":
        conf["connect"] |= {"timeout_ms": -1, "exit_on_failure": False}
    files = folder.resolve()
    key, cert = str(files / f"{member.name}.key"), str(files / f"{member.name}.crt")
    conf["transport"] = {
        "link": {
            "protocols": ["tls"],
            "tls": {
                "root_ca_certificate": str(files / CA_CERT),
                "listen_private_key": key,
                "listen_certificate": cert,
                "connect_private_key": key,
                "connect_certificate": cert,
                "enable_mtls": True,
                "verify_name_on_connect": True,
            },
            "tx": {"lease": net.lease_ms, "keep_alive": 4},
            "rx": {"max_message_size": MAX_MESSAGE_SIZE},
        },
        "shared_memory": {"enabled": False},
    }
    conf["access_control"] = access_control(fleet, member.name, members, net.shape)
    return conf


def subject_alt_names(net: NetworkSettings) -> list[str]:
    """Names a node's certificate is valid for: loopback, and the hosts robots and the hub listen on."""
    out = ["localhost", "127.0.0.1"]
    for host in (net.host, endpoint_host(net.hub_endpoint)):
        if host and host not in out and host not in ("0.0.0.0", "::"):
            out.append(host)
    return out


def _san(name: str):  # -> x509.GeneralName
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        return x509.DNSName(name)


def _certificate(fleet: str, common_name: str, key, issuer, now: datetime, not_after: datetime, *, ca: bool):
    """A certificate builder for ``key`` (-> x509.CertificateBuilder): subject, issuer (None: itself),
    validity, and usage: signatures only; a CA also signs certificates and revocation lists."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    subject = x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"convoy fleet {fleet}"),
            x509.NameAttribute(NameOID.COMMON_NAME, common_name),
        ]
    )
    usage = x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=ca,
        crl_sign=ca,
        encipher_only=False,
        decipher_only=False,
    )
    return (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject if issuer is None else issuer)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - CLOCK_SKEW)
        .not_valid_after(not_after)
        .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), critical=True)
        .add_extension(usage, critical=True)
    )


def make_ca(fleet: str, now: datetime, days: int = CA_DAYS) -> tuple[bytes, bytes]:
    """A fleet's certificate authority: (key PEM, certificate PEM)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec

    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        _certificate(fleet, f"{fleet} fleet CA", key, None, now, now + timedelta(days=days), ca=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return _key_pem(key), _cert_pem(cert)


def make_node_cert(
    ca_key_pem: bytes, ca_cert_pem: bytes, fleet: str, name: str, sans: Sequence[str], now: datetime, days: int
) -> tuple[bytes, bytes]:
    """A node's (key PEM, certificate PEM), signed by the fleet CA, common name ``name``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    ca_key = serialization.load_pem_private_key(ca_key_pem, password=None)
    ca_cert = x509.load_pem_x509_certificate(ca_cert_pem)
    key = ec.generate_private_key(ec.SECP256R1())
    not_after = min(now + timedelta(days=days), ca_cert.not_valid_after_utc)
    cert = (
        _certificate(fleet, name, key, ca_cert.subject, now, not_after, ca=False)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False
        )
        .add_extension(x509.SubjectAlternativeName([_san(s) for s in sans]), critical=False)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_cert.public_key()),  # type: ignore[arg-type]
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())  # type: ignore[arg-type]
    )
    return _key_pem(key), _cert_pem(cert)


def _key_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _cert_pem(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def _dump(value: object, indent: str = "") -> str:
    """JSON (valid json5) with one key per line and lists of plain values on one line: readable configs."""
    inner = indent + "  "
    if isinstance(value, dict) and value:
        items = [f"{inner}{json.dumps(k)}: {_dump(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[\n" + ",\n".join(inner + _dump(v, inner) for v in value) + f"\n{indent}]"
    return json.dumps(value)


def _write(path: Path, data: bytes | str, mode: int) -> None:
    """Create ``path`` with ``mode`` from the start (a key is never readable by others, not even briefly)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data.encode() if isinstance(data, str) else data)


def init_fleet(
    out: Path,
    fleet: str,
    robots: Sequence[tuple[str, int]],
    net: NetworkSettings,
    *,
    simulated: bool,
    now: datetime,
    days: int = DEFAULT_DAYS,
    topology: str = "",
) -> list[Member]:
    """Write a new fleet folder ``out`` (which must not exist) for ``robots`` ((id, rank), head first).

    Everything is written into a temporary folder beside ``out`` and renamed onto it at the end, so
    ``out`` is either whole or absent. Errors (an existing ``out``, a folder that cannot be written)
    are one-line ConfigErrors.
    """
    try:
        check_name("fleet", fleet)
    except ValueError as exc:
        raise ConfigError(f"--fleet: {exc}") from None
    if not 1 <= days <= CA_DAYS:
        raise ConfigError(f"--days must be in [1, {CA_DAYS}], got {days}")
    out = Path(out)
    if out.exists() or out.is_symlink():
        raise ConfigError(f"--out {out}: already exists; fleet init never overwrites a fleet's keys")
    if net.shape == "hub" and not (net.hub_endpoint.startswith(("tcp/", "tls/")) and endpoint_host(net.hub_endpoint)):
        raise ConfigError(f"network.hub_endpoint must be tcp/HOST:PORT or tls/HOST:PORT, got {net.hub_endpoint!r}")
    members = members_of(robots, net.shape, simulated)
    tmp = out.with_name(f".{out.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir(mode=0o700)
    except OSError as exc:
        above = next((a for a in out.parents if a.exists()), None)
        if above is not None and not above.is_dir():
            raise ConfigError(f"--out {out}: cannot create the folder: {above} is not a folder") from None
        raise ConfigError(f"--out {out}: cannot create the folder: {exc.strerror or exc}") from None
    try:
        ca_key, ca_cert = make_ca(fleet, now)
        _write(tmp / CA_KEY, ca_key, 0o600)
        _write(tmp / CA_CERT, ca_cert, 0o644)
        sans = subject_alt_names(net)
        for m in members:
            key, cert = make_node_cert(ca_key, ca_cert, fleet, m.name, sans, now, days)
            _write(tmp / f"{m.name}.key", key, 0o600)
            _write(tmp / f"{m.name}.crt", cert, 0o644)
            header = (
                f"// Zenoh config of {m.name} ({m.role}) in fleet {fleet}, made by `convoy fleet init`"
                f"{f' from {topology}' if topology else ''}.\n"
                f"// Use it with `--secure {out}` (convoy re-points the key paths at that folder) or as is with zenohd.\n"
            )
            _write(tmp / f"{m.name}.json5", header + _dump(node_config(fleet, m, members, net, out)) + "\n", 0o644)
        manifest = {
            "version": MANIFEST_VERSION,
            "fleet": fleet,
            "topology": topology,
            "shape": net.shape,
            "lease_ms": net.lease_ms,
            "debounce_ms": net.debounce_ms or None,
            "hub_endpoint": _tls(net.hub_endpoint) if net.shape == "hub" else None,
            "created": now.isoformat(timespec="seconds"),
            "nodes": {m.name: {"role": m.role, **({"rank": m.rank} if m.rank is not None else {})} for m in members},
        }
        _write(tmp / MANIFEST, json.dumps(manifest, indent=2) + "\n", 0o644)
        tmp.chmod(0o755)
        os.rename(tmp, out)  # fails if a non-empty ``out`` appeared meanwhile
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write the fleet: {exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return members


def fleet_of(folder: Path) -> str:
    """The fleet name a fleet folder was made for."""
    return read_manifest(folder)["fleet"]


def check_fleet_folder(
    folder: Path, fleet: str, robots: Sequence[tuple[str, int]], net: NetworkSettings, *, world: bool
) -> None:
    """A fleet folder must be the one of this convoy (fleet, shape, robots and ranks, hub, world), or a
    launch would start processes whose keys or rules are another convoy's: a one-line ConfigError."""
    m = read_manifest(folder)
    where = f"--secure {folder}"
    if m["fleet"] != fleet:
        raise ConfigError(f"{where}: made for fleet {m['fleet']!r}, not {fleet!r}")
    if m.get("shape") != net.shape:
        raise ConfigError(f"{where}: made for the {m.get('shape')} shape, the topology's is {net.shape}")
    have = {n: v.get("rank") for n, v in m["nodes"].items() if v["role"] == "robot"}
    want = dict(robots)
    if have != want:

        def show(d: dict) -> str:
            return ", ".join(f"{r} (rank {k})" for r, k in sorted(d.items(), key=lambda rk: rk[1]))

        raise ConfigError(f"{where}: made for robots {show(have)}; the topology has {show(want)}")
    if net.shape == "hub" and m.get("hub_endpoint") != _tls(net.hub_endpoint):
        raise ConfigError(f"{where}: made for the hub {m.get('hub_endpoint')}, the topology's is {net.hub_endpoint}")
    if world and "world" not in m["nodes"]:
        raise ConfigError(f"{where}: has no world (made from a topology without [simulation])")
