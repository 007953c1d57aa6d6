"""A CA and the certificates of a robot's telemetry: ``wmr certs DIR`` (docs/security.md).

One CA signs everything (EC P-256 keys, as the openssl recipe in docs/security.md makes them):

- ``ca.crt``, ``ca.key``: the CA (keep ``ca.key`` offline once the certificates are made);
- ``robot.crt``, ``robot.key``: the robot, CN = its ``robot_id``, a TLS server and client whose
  subjectAltName holds the names and addresses the operators connect to (zenoh verifies it);
- ``<cn>.crt``, ``<cn>.key``: one TLS client certificate per operator and viewer common name, the
  names ``telemetry.access_control`` matches.

The default names are those of configs/robot.yaml (``tls/ca.crt``, ``tls/robot.crt``,
``tls/robot.key``, robot ``wmr-1``, operator ``operator-alice``, viewer ``dashboard``), so
``wmr certs configs/tls`` makes the files ``wmr check-config configs/robot.yaml`` looks for. Existing
keys or certificates are never overwritten unless ``force``; private keys are written mode 0600.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import ipaddress
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cryptography.x509 import GeneralName

# configs/robot.yaml's names (tests/runtime/telemetry/test_telemetry_certs.py checks that they agree).
DEFAULT_ROBOT_ID = "wmr-1"
DEFAULT_OPERATORS = ("operator-alice",)
DEFAULT_VIEWERS = ("dashboard",)
CA_CN = "wmr-fleet-ca"
_CN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")  # also a safe file name


class CertsError(Exception):
    """The certificates cannot be made as asked (exit 2); the message says why."""


@dataclass(frozen=True, slots=True)
class CertsPlan:
    """What to make. ``robot_san``: ``DNS:name`` or ``IP:address`` entries (or bare names/addresses)."""

    robot_id: str = DEFAULT_ROBOT_ID
    operators: tuple[str, ...] = DEFAULT_OPERATORS
    viewers: tuple[str, ...] = DEFAULT_VIEWERS
    robot_san: tuple[str, ...] = ()
    ca_days: int = 3650
    days: int = 365
    ca_file: str = "ca.crt"
    cert_file: str = "robot.crt"
    key_file: str = "robot.key"
    ca_key_file: str = field(default="ca.key")

    def clients(self) -> list[tuple[str, str]]:
        """(common name, role) of every client certificate."""
        return [(cn, "operator") for cn in self.operators] + [(cn, "viewer") for cn in self.viewers]

    def files(self) -> list[str]:
        out = [self.ca_file, self.ca_key_file, self.cert_file, self.key_file]
        for cn, _ in self.clients():
            out += [f"{cn}.crt", f"{cn}.key"]
        return out

    def check(self) -> None:
        for cn in [self.robot_id, *self.operators, *self.viewers]:
            if not _CN.match(cn):
                raise CertsError(
                    f"common name {cn[:70]!r}: expected 1-64 characters of A-Z a-z 0-9 . _ - (it is also a file name)"
                )
        names = [self.robot_id, *self.operators, *self.viewers]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise CertsError(f"common name(s) {', '.join(dup)} given twice: each certificate needs its own")
        files = self.files()
        if len(set(files)) != len(files):
            raise CertsError("two certificates would be written to the same file name")
        if not (1 <= self.days <= 3650 and 1 <= self.ca_days <= 7300):
            raise CertsError("--days must be 1..3650 (and the CA's 1..7300)")
        for s in self.robot_san:
            _san(s)


@dataclass(frozen=True, slots=True)
class CertsResult:
    directory: Path
    written: list[str]

    def text(self) -> str:
        return f"wmr certs: {len(self.written)} files in {self.directory}: {', '.join(self.written)}"


def _san(entry: str) -> GeneralName:
    from cryptography import x509

    kind, sep, value = entry.partition(":")
    if not sep:
        kind, value = ("IP", entry) if _is_ip(entry) else ("DNS", entry)
    kind = kind.upper()
    if kind == "IP":
        try:
            return x509.IPAddress(ipaddress.ip_address(value))
        except ValueError:
            raise CertsError(f"--san {entry[:70]!r}: not an IP address") from None
    if kind == "DNS" and re.fullmatch(r"[A-Za-z0-9*][A-Za-z0-9.*-]{0,252}", value):
        return x509.DNSName(value)
    raise CertsError(f"--san {entry[:70]!r}: expected DNS:name or IP:address")


def _is_ip(text: str) -> bool:
    try:
        ipaddress.ip_address(text)
    except ValueError:
        return False
    return True


def default_robot_san(robot_id: str) -> tuple[str, ...]:
    """The robot's names when none are given: its id, ``<id>.local``, and this machine's loopback."""
    return (f"DNS:{robot_id}", f"DNS:{robot_id}.local", "DNS:localhost", "IP:127.0.0.1")


def make_certs(directory: Path, plan: CertsPlan | None = None, *, force: bool = False) -> CertsResult:
    """Write the CA and every certificate of ``plan`` into ``directory`` (created if missing)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    plan = plan or CertsPlan()
    plan.check()
    if directory.exists() and not directory.is_dir():
        raise CertsError(f"{directory}: exists and is not a directory")
    present = [n for n in plan.files() if (directory / n).exists() or (directory / n).is_symlink()]
    if present and not force:
        raise CertsError(
            f"{directory}: {', '.join(present[:4])}{' ...' if len(present) > 4 else ''} already exist(s): "
            "not overwritten (--force replaces them, and every certificate the old CA signed stops working)"
        )
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CertsError(f"{directory}: cannot create: {exc.strerror or exc}") from None

    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)  # a little slack for clocks behind ours

    def name(cn: str) -> x509.Name:
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        x509.CertificateBuilder()
        .subject_name(name(CA_CN))
        .issuer_name(name(CA_CN))
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(now + dt.timedelta(days=plan.ca_days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
        .sign(ca_key, hashes.SHA256())
    )

    def leaf(cn: str, sans: Sequence[str]) -> tuple[bytes, bytes]:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(name(cn))
            .issuer_name(ca.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now)
            .not_valid_after(now + dt.timedelta(days=plan.days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.KeyUsage(True, False, True, False, False, False, False, False, False), critical=True
            )
            .add_extension(
                x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                critical=False,
            )
            .add_extension(x509.SubjectAlternativeName([_san(s) for s in sans]), critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
            )
            .sign(ca_key, hashes.SHA256())
        )
        return cert.public_bytes(serialization.Encoding.PEM), _key_pem(key)

    def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
        return key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )

    out: dict[str, tuple[bytes, bool]] = {
        plan.ca_file: (ca.public_bytes(serialization.Encoding.PEM), False),
        plan.ca_key_file: (_key_pem(ca_key), True),
    }
    crt, key = leaf(plan.robot_id, plan.robot_san or default_robot_san(plan.robot_id))
    out[plan.cert_file], out[plan.key_file] = (crt, False), (key, True)
    for cn, _ in plan.clients():
        crt, key = leaf(cn, (f"DNS:{cn}",))
        out[f"{cn}.crt"], out[f"{cn}.key"] = (crt, False), (key, True)
    for fname, (data, secret) in out.items():
        _write(directory / fname, data, 0o600 if secret else 0o644, replace=force)
    return CertsResult(directory, list(out))


def _write(path: Path, data: bytes, mode: int, *, replace: bool) -> None:
    """Write ``data`` with ``mode`` from the start (a key is never readable by others, not even briefly)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, mode)  # the umask may have taken bits off a certificate's 0644
        if replace:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)  # fails if the file appeared since the check: never overwritten
            tmp.unlink()
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise CertsError(f"{path}: cannot write: {exc.strerror or exc}") from None
