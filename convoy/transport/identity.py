"""One node's identity in a secured fleet: its files, read back from a fleet folder and checked.

``convoy fleet init`` (:mod:`convoy.transport.security`) writes a fleet folder: ``fleet.json`` (the
manifest: fleet name, network shape, every node with its role and rank), ``ca.crt`` (the fleet's
certificate authority), and per node ``<name>.key`` (mode 0600), ``<name>.crt`` (common name = the
node's name) and ``<name>.json5`` (its Zenoh config: mTLS links and access control). A node is a
robot (its id), ``shore``, ``world`` or ``router``.

:func:`load_identity` is what ``--secure DIR`` runs before any session opens: every problem (a
missing file, a key others can read, a certificate for another node or from another CA, a key that
is not the certificate's, an expired certificate) is a :class:`~convoy.settings.ConfigError` of one
line, so the command exits 2 instead of joining the fleet as someone else or not at all.
"""

from __future__ import annotations

import json
import stat
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from convoy.settings import ConfigError

MANIFEST = "fleet.json"
CA_CERT = "ca.crt"
CA_KEY = "ca.key"
ROLES = ("robot", "shore", "world", "router")
"""Node roles; a robot's node name is its id, the others are named after their role."""
MANIFEST_VERSION = 1


@dataclass(frozen=True)
class NodeIdentity:
    """A checked node of a fleet folder: who it is and where its files are."""

    dir: Path
    name: str
    role: str
    rank: int | None
    fleet: str
    shape: str
    lease_ms: int
    debounce_ms: int | None

    @property
    def ca(self) -> Path:
        return self.dir / CA_CERT

    @property
    def cert(self) -> Path:
        return self.dir / f"{self.name}.crt"

    @property
    def key(self) -> Path:
        return self.dir / f"{self.name}.key"

    @property
    def config(self) -> Path:
        return self.dir / f"{self.name}.json5"

    def check_robot(self, robot_id: str, rank: int, source: str) -> None:
        """A robot's config must be the robot of this key, at the rank its token is allowed."""
        if self.role != "robot" or self.name != robot_id:
            raise ConfigError(f"{source}: robot {robot_id!r} is not the node of {self.cert}")
        if self.rank != rank:
            raise ConfigError(
                f"{source}: rank {rank}, but fleet {self.fleet} ({self.dir}) gives {robot_id} rank {self.rank}: "
                f"the only token it may declare is alive/{self.rank}/{robot_id}"
            )


def read_manifest(folder: Path) -> dict:
    """The manifest of a fleet folder (checked for shape); a ConfigError naming the folder if it is not one."""
    path = Path(folder) / MANIFEST
    if not Path(folder).is_dir():
        raise ConfigError(f"--secure {folder}: no such folder (make one with convoy fleet init)")
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(
            f"--secure {folder}: not a fleet folder (no {MANIFEST}; make one with convoy fleet init)"
        ) from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a fleet manifest: {exc}") from None
    nodes = data.get("nodes") if isinstance(data, dict) else None
    if (
        not isinstance(nodes, dict)
        or data.get("version") != MANIFEST_VERSION
        or not isinstance(data.get("fleet"), str)
        or not all(isinstance(v, dict) and v.get("role") in ROLES for v in nodes.values())
    ):
        raise ConfigError(f"{path}: not a fleet manifest of version {MANIFEST_VERSION} (made by convoy fleet init)")
    return data


def load_identity(folder: Path | str, name: str, now: datetime | None = None) -> NodeIdentity:
    """Read and check node ``name`` of the fleet folder ``folder`` (``now``: for the validity check).

    Checks, each a one-line ConfigError: the manifest names the node; its certificate, key and
    config exist; the key is readable by its owner only; the certificate is the fleet CA's, for
    this node's name, valid at ``now``; the key is the certificate's.
    """
    folder = Path(folder)
    manifest = read_manifest(folder)
    node = manifest["nodes"].get(name)
    if node is None:
        known = ", ".join(sorted(manifest["nodes"]))
        raise ConfigError(f"--secure {folder}: fleet {manifest['fleet']} has no node {name!r} (its nodes: {known})")
    ident = NodeIdentity(
        dir=folder,
        name=name,
        role=node["role"],
        rank=node.get("rank"),
        fleet=manifest["fleet"],
        shape=manifest.get("shape", "local"),
        lease_ms=int(manifest.get("lease_ms", 1000)),
        debounce_ms=manifest.get("debounce_ms") or None,
    )
    for path in (ident.ca, ident.cert, ident.key, ident.config):
        if not path.is_file():
            raise ConfigError(f"{path}: no such file (node {name} of fleet {ident.fleet})")
    mode = stat.S_IMODE(ident.key.stat().st_mode)
    if mode & 0o077:
        raise ConfigError(f"{ident.key}: readable by others (mode {mode:04o}); a private key must be 0600")
    check_certificate(ident, now or datetime.now(UTC))
    return ident


def _read_cert(path: Path):  # -> x509.Certificate
    from cryptography import x509

    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except ValueError:
        raise ConfigError(f"{path}: not a PEM certificate") from None


def common_name(cert) -> str | None:  # cert: x509.Certificate
    from cryptography.x509.oid import NameOID

    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else None


def check_certificate(ident: NodeIdentity, now: datetime) -> None:
    """The node's certificate: the fleet CA's, for this node, valid at ``now``, matching its key."""
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives import serialization

    ca = _read_cert(ident.ca)
    cert = _read_cert(ident.cert)
    cn = common_name(cert)
    what = f"robot {ident.name!r}" if ident.role == "robot" else f"the {ident.role}"
    if cn != ident.name:
        raise ConfigError(f"{ident.cert}: the certificate is for {cn!r}, not for {what}")
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        raise ConfigError(f"{ident.cert}: not signed by this fleet's CA ({ident.ca})") from None
    if not cert.not_valid_before_utc <= now <= cert.not_valid_after_utc:
        raise ConfigError(
            f"{ident.cert}: valid from {cert.not_valid_before_utc:%Y-%m-%d %H:%M} to "
            f"{cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC, not now ({now:%Y-%m-%d %H:%M})"
        )
    try:
        key = serialization.load_pem_private_key(ident.key.read_bytes(), password=None)
    except (ValueError, TypeError):
        raise ConfigError(f"{ident.key}: not an unencrypted PEM private key") from None
    raw = serialization.PublicFormat.SubjectPublicKeyInfo
    pem = serialization.Encoding.PEM
    if key.public_key().public_bytes(pem, raw) != cert.public_key().public_bytes(pem, raw):
        raise ConfigError(f"{ident.key}: not the key of {ident.cert} ({cn})")
