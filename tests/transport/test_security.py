"""Fleet folders (``convoy fleet init``) and the access rules they hold, without a network.

The rules are checked with Zenoh's own key-expression matcher: a message is allowed when a rule
for its kind and direction has a key expression that *includes* the message's (what Zenoh's access
control does), so these tests say what a node of a fleet may and may not do on each of its links.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from convoy.settings import ConfigError
from convoy.transport import NetworkOptions, zenoh_config
from convoy.transport.identity import load_identity
from convoy.transport.security import access_control, init_fleet, links, make_ca, members_of, reach
from convoy.transport.settings import NetworkSettings

NOW = datetime(2026, 12, 16, 12, 0, tzinfo=UTC)
ROBOTS = [(f"aqua-{i}", i) for i in range(5)]
F = "convoy/f1"


def fleet_folder(tmp_path: Path, shape: str = "local", simulated: bool = True, name: str = "fleet") -> Path:
    out = tmp_path / name
    net = NetworkSettings(shape=shape, hub_endpoint="tcp/127.0.0.1:17447")
    init_fleet(out, "f1", ROBOTS, net, simulated=simulated, now=NOW)
    return out


def allowed(acl: dict, far: str, flow: str, message: str, key: str) -> bool:
    """Whether ``acl`` lets ``message`` on ``key`` cross a link with ``far`` in direction ``flow``."""
    import zenoh

    policy = next((p for p in acl["policies"] if far in p["subjects"]), None)
    if policy is None:
        return False  # default deny: a name the fleet does not know
    rules = {r["id"]: r for r in acl["rules"]}
    return any(
        message in rules[rid]["messages"]
        and flow in rules[rid]["flows"]
        and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rules[rid]["key_exprs"])
        for rid in policy["rules"]
    )


def acl_of(shape: str, node: str, simulated: bool = True) -> dict:
    return access_control("f1", node, members_of(ROBOTS, shape, simulated), shape)


# (node holding the rules, far end of the link, direction, message, key, allowed?)
LOCAL = [
    ("aqua-4", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/3/aqua-3", True),
    ("aqua-4", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/0/aqua-3", False),
    ("aqua-4", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/0/evil", False),
    ("aqua-4", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/3/aqua-4", False),
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/robot/aqua-3/state", True),
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/robot/aqua-3/telemetry", True),
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/robot/aqua-1/state", False),
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/robot/aqua-1/cmd", False),
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/robot/*/state", False),  # a wildcard put is not "its own"
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/robot/**", False),
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/sim/truth", False),
    ("aqua-4", "aqua-3", "ingress", "declare_queryable", f"{F}/robot/aqua-1/state/@adv/pub/x/1/_", False),
    # advanced pub/sub on its own keys: the publisher's cache, its detection token and heartbeats
    ("aqua-4", "aqua-3", "ingress", "declare_queryable", f"{F}/robot/aqua-3/state/@adv/pub/ab12/7/_", True),
    ("aqua-4", "aqua-3", "ingress", "liveliness_token", f"{F}/robot/aqua-3/state/@adv/pub/ab12/7/_", True),
    ("aqua-4", "aqua-3", "ingress", "put", f"{F}/robot/aqua-3/telemetry/@adv/pub/ab12/7/_", True),
    ("aqua-4", "aqua-3", "ingress", "reply", f"{F}/robot/aqua-3/state", True),
    ("aqua-4", "aqua-3", "ingress", "declare_subscriber", f"{F}/robot/aqua-2/state", True),
    ("aqua-4", "aqua-3", "ingress", "declare_subscriber", f"{F}/robot/aqua-3/camera", True),
    ("aqua-4", "aqua-3", "ingress", "declare_subscriber", f"{F}/robot/aqua-4/camera", False),
    ("aqua-4", "aqua-3", "ingress", "declare_liveliness_subscriber", f"{F}/alive/*/*", True),
    ("aqua-4", "aqua-3", "egress", "put", f"{F}/robot/aqua-4/state", True),
    ("aqua-4", "aqua-3", "egress", "put", f"{F}/robot/aqua-4/telemetry", False),  # what aqua-3 need not read
    ("aqua-4", "aqua-3", "egress", "declare_subscriber", f"{F}/robot/aqua-3/state", True),
    ("aqua-4", "aqua-3", "egress", "query", f"{F}/robot/aqua-3/state/@adv/**", True),
    ("aqua-1", "world", "ingress", "put", f"{F}/robot/aqua-1/camera", True),
    ("aqua-1", "world", "ingress", "put", f"{F}/robot/aqua-1/cmd", False),
    ("aqua-1", "world", "ingress", "liveliness_token", f"{F}/alive/0/world", False),
    ("world", "aqua-1", "ingress", "put", f"{F}/robot/aqua-1/cmd", True),
    ("world", "aqua-1", "ingress", "put", f"{F}/robot/aqua-2/cmd", False),
    ("world", "aqua-1", "ingress", "put", f"{F}/robot/aqua-1/camera", True),  # its own key: harmless
    ("aqua-1", "shore", "ingress", "put", f"{F}/robot/aqua-1/cmd", False),  # the shore sends nothing
    ("aqua-1", "shore", "ingress", "liveliness_token", f"{F}/alive/0/shore", False),
    ("aqua-1", "shore", "ingress", "liveliness_token", f"{F}/robot/*/state/@adv/sub/ab12/3/_", True),
    ("aqua-1", "shore", "ingress", "declare_subscriber", f"{F}/**", True),
    ("aqua-1", "shore", "egress", "put", f"{F}/robot/aqua-1/telemetry", True),
    ("aqua-1", "stranger", "ingress", "put", f"{F}/robot/stranger/state", False),  # not a fleet node
    ("aqua-1", "router", "ingress", "put", f"{F}/robot/aqua-0/state", False),  # no router in this shape
]
HUB = [
    ("router", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/3/aqua-3", True),
    ("router", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/0/evil", False),
    ("router", "aqua-3", "ingress", "put", f"{F}/robot/aqua-1/cmd", False),
    ("router", "aqua-3", "ingress", "put", f"{F}/robot/aqua-3/cmd", True),
    ("router", "aqua-3", "egress", "put", f"{F}/robot/aqua-2/state", True),
    ("router", "aqua-3", "egress", "put", f"{F}/robot/aqua-2/camera", False),
    ("router", "world", "egress", "put", f"{F}/robot/aqua-2/cmd", True),
    ("router", "shore", "egress", "put", f"{F}/robot/aqua-2/camera", True),
    ("router", "shore", "ingress", "put", f"{F}/robot/aqua-2/cmd", False),
    # a robot links only with the router, which relays what it has checked
    ("aqua-1", "router", "ingress", "put", f"{F}/robot/aqua-0/state", True),
    ("aqua-1", "router", "ingress", "liveliness_token", f"{F}/alive/0/aqua-0", True),
    ("aqua-1", "aqua-0", "ingress", "put", f"{F}/robot/aqua-0/state", False),
]
MESH = [
    # aqua-3 relays for aqua-4 toward aqua-2, so aqua-2 takes aqua-4's keys from it, never aqua-1's
    ("aqua-2", "aqua-3", "ingress", "put", f"{F}/robot/aqua-4/state", True),
    ("aqua-2", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/4/aqua-4", True),
    ("aqua-2", "aqua-3", "ingress", "put", f"{F}/robot/aqua-1/state", False),
    ("aqua-2", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/0/aqua-0", False),
    ("aqua-2", "aqua-3", "ingress", "liveliness_token", f"{F}/alive/1/aqua-3", False),
    ("aqua-2", "aqua-1", "ingress", "put", f"{F}/robot/aqua-0/state", True),
    ("aqua-2", "aqua-1", "ingress", "put", f"{F}/robot/aqua-3/state", False),
    ("aqua-2", "aqua-4", "ingress", "put", f"{F}/robot/aqua-4/state", False),  # no direct link in a mesh
    ("aqua-0", "shore", "ingress", "put", f"{F}/robot/aqua-0/cmd", False),
]


@pytest.mark.parametrize(
    "shape,node,far,flow,message,key,expected",
    [("local", *c) for c in LOCAL] + [("hub", *c) for c in HUB] + [("mesh", *c) for c in MESH],
    ids=lambda v: v if isinstance(v, str) and "/" not in v else None,
)
def test_what_each_node_may_do_on_each_link(shape, node, far, flow, message, key, expected) -> None:
    assert allowed(acl_of(shape, node), far, flow, message, key) is expected


def test_reach_follows_the_relays_of_each_shape() -> None:
    members = members_of(ROBOTS, "mesh", simulated=True)
    graph, relays = links(members, "mesh")
    assert reach("aqua-2", "aqua-3", graph, relays) == {"aqua-3", "aqua-4", "world"}
    assert reach("aqua-2", "aqua-1", graph, relays) == {"aqua-1", "aqua-0", "world", "shore"}
    graph, relays = links(members_of(ROBOTS, "local", simulated=True), "local")
    assert reach("aqua-2", "aqua-3", graph, relays) == {"aqua-3"}
    graph, relays = links(members_of(ROBOTS, "hub", simulated=False), "hub")
    assert graph["aqua-2"] == {"router"}
    assert reach("aqua-2", "router", graph, relays) == {"router", "aqua-0", "aqua-1", "aqua-3", "aqua-4", "shore"}


@pytest.mark.parametrize("shape", ["local", "mesh", "hub"])
def test_every_config_loads_in_zenoh_with_tls_only_and_access_control(tmp_path: Path, shape: str) -> None:
    import zenoh

    out = fleet_folder(tmp_path, shape)
    manifest = json.loads((out / "fleet.json").read_text())
    expected = {*(r for r, _ in ROBOTS), "shore", "world"} | ({"router"} if shape == "hub" else set())
    assert set(manifest["nodes"]) == expected
    for node in manifest["nodes"]:
        conf = zenoh.Config.from_file(str(out / f"{node}.json5"))
        assert json.loads(conf.get_json("transport/link/protocols")) == ["tls"]
        assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
        acl = json.loads(conf.get_json("access_control"))
        assert acl["enabled"] is True and acl["default_permission"] == "deny"
        for key in ("listen/endpoints", "connect/endpoints"):
            assert all(e.startswith("tls/") for e in json.loads(conf.get_json(key)))
        # and through --secure: the key paths point at the folder where it is now
        moved = tmp_path / f"moved-{shape}"
        if not moved.exists():
            shutil.copytree(out, moved)
        conf = zenoh_config(NetworkOptions(fleet="f1", identity=load_identity(moved, node, NOW)))
        assert json.loads(conf.get_json("transport/link/tls/connect_private_key")) == str(
            moved.resolve() / f"{node}.key"
        )


def test_keys_are_private_and_certificates_name_their_node(tmp_path: Path) -> None:
    from cryptography import x509
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    out = fleet_folder(tmp_path)
    ca = x509.load_pem_x509_certificate((out / "ca.crt").read_bytes())
    for path in sorted(out.glob("*.key")):
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    for node in ("aqua-0", "aqua-4", "shore", "world"):
        cert = x509.load_pem_x509_certificate((out / f"{node}.crt").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == node
        cert.verify_directly_issued_by(ca)
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert set(eku) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert "localhost" in san.get_values_for_type(x509.DNSName)
        assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
        assert cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is False


def _swap(out: Path, node: str, other: str, *suffixes: str) -> None:
    for suffix in suffixes:
        shutil.copyfile(out / f"{other}{suffix}", out / f"{node}{suffix}")


def _foreign(out: Path, tmp_path: Path) -> None:
    other = fleet_folder(tmp_path, name="other")
    shutil.copyfile(other / "aqua-1.crt", out / "aqua-1.crt")
    shutil.copyfile(other / "aqua-1.key", out / "aqua-1.key")


IDENTITY_ERRORS = [
    (
        "another robot's key and certificate",
        lambda out, _: _swap(out, "aqua-1", "aqua-3", ".crt", ".key"),
        "aqua-1.crt: the certificate is for 'aqua-3', not for robot 'aqua-1'",
    ),
    ("another robot's key", lambda out, _: _swap(out, "aqua-1", "aqua-3", ".key"), "aqua-1.key: not the key of"),
    ("another fleet's certificate", _foreign, "aqua-1.crt: not signed by this fleet's CA"),
    ("a key others can read", lambda out, _: os.chmod(out / "aqua-1.key", 0o644), "readable by others (mode 0644)"),
    ("a missing key", lambda out, _: (out / "aqua-1.key").unlink(), "aqua-1.key: no such file"),
    (
        "a broken certificate",
        lambda out, _: (out / "aqua-1.crt").write_text("junk"),
        "aqua-1.crt: not a PEM certificate",
    ),
    ("no manifest", lambda out, _: (out / "fleet.json").unlink(), "not a fleet folder (no fleet.json"),
]


@pytest.mark.parametrize("what,damage,message", IDENTITY_ERRORS, ids=[c[0] for c in IDENTITY_ERRORS])
def test_a_node_refuses_an_identity_that_is_not_its_own(tmp_path: Path, what, damage, message: str) -> None:
    out = fleet_folder(tmp_path)
    load_identity(out, "aqua-1", NOW)  # whole: loads
    damage(out, tmp_path)
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")) as exc:
        load_identity(out, "aqua-1", NOW)
    assert "\n" not in str(exc.value)


def test_certificates_are_checked_against_the_clock_given(tmp_path: Path) -> None:
    out = fleet_folder(tmp_path)
    load_identity(out, "aqua-1", NOW + timedelta(days=700))
    with pytest.raises(ConfigError, match="aqua-1.crt: valid from"):
        load_identity(out, "aqua-1", NOW + timedelta(days=731))
    with pytest.raises(ConfigError, match="aqua-1.crt: valid from"):
        load_identity(out, "aqua-1", NOW - timedelta(hours=2))
    with pytest.raises(ConfigError, match="fleet f1 has no node 'aqua-9'"):
        load_identity(out, "aqua-9", NOW)


def test_init_never_overwrites_and_leaves_nothing_behind_on_failure(tmp_path: Path) -> None:
    out = fleet_folder(tmp_path)
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(ConfigError, match="already exists"):
        fleet_folder(tmp_path)
    assert sorted(p.name for p in out.iterdir()) == before
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="already exists"):
        fleet_folder(tmp_path, name="empty")
    with pytest.raises(ConfigError, match="reserved"):
        init_fleet(tmp_path / "x", "f1", [("shore", 0)], NetworkSettings(), simulated=False, now=NOW)
    assert not (tmp_path / "x").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    assert make_ca("f1", NOW)[1].startswith(b"-----BEGIN CERTIFICATE-----")
