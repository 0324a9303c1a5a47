"""A graph's key folder: one certificate authority, one certificate and one password
per subject (a node, the launcher, the recorder, the read-only tools), made with the
``cryptography`` library and read back by :func:`load_keys`.

Layout of ``DIR`` (every file mode 0600, the folders 0700)::

    ca.pem              the CA's certificate (self-signed, ECDSA P-256)
    ca.key              the CA's private key: needed only to add subjects later
    certs/NAME.pem      NAME's certificate, common name NAME, signed by the CA
    certs/NAME.key      NAME's private key
    users.txt           ``NAME:PASSWORD`` lines: Zenoh's ``usrpwd`` dictionary file
    keys.json           what is here: subjects, fingerprints, creation times (no secret)

A certificate is what Zenoh's TLS link checks with ``enable_mtls`` (both ends show one
signed by ``root_ca_certificate``), and its common name is what Zenoh's access control
matches a subject's ``cert_common_names`` against. The passwords are Zenoh's user-password
authentication (``transport/auth/usrpwd``): a symmetric scheme, so every session that
checks them holds the dictionary of all of them. The certificates carry the subject name
and ``127.0.0.1`` as alternative names, with both server and client usage, because each
session of a peer graph both listens and connects.

Running :func:`init_keys` again on a folder keeps what is there and adds the subjects
that are missing (same CA), so a launch file that gains a node needs one more run.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import re
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from stack.errors import ConfigError

CA_CERT = "ca.pem"
CA_KEY = "ca.key"
CERTS = "certs"
USERS = "users.txt"
MANIFEST = "keys.json"
VALID_DAYS = 825
"""Certificate lifetime: the CA/Browser Forum's former ceiling for leaf certificates."""
SUBJECT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
"""A subject is named like a node (``stack.launch.spec.NAME_RE``): no ``:`` (the
dictionary's separator), no ``/``."""


@dataclass(frozen=True)
class SubjectKeys:
    """One subject's files (paths only; nothing here holds a secret's value)."""

    name: str
    certificate: Path
    private_key: Path
    fingerprint_sha256: str


@dataclass(frozen=True)
class KeyFolder:
    """A key folder as :func:`load_keys` found it."""

    root: Path
    ca_certificate: Path
    users_file: Path
    subjects: dict[str, SubjectKeys]
    created: dict[str, str]

    def subject(self, name: str) -> SubjectKeys:
        """NAME's files; ConfigError naming the command that adds them."""
        try:
            return self.subjects[name]
        except KeyError:
            raise ConfigError(
                f"{self.root}: no certificate for {name!r}; run `antfield keys init "
                f"{self.root} --name {name}` (or --launch FILE) to add it"
            ) from None

    def password(self, name: str) -> str:
        """NAME's password from the dictionary file (for its session's config only)."""
        for user, pwd in _read_users(self.users_file).items():
            if user == name:
                return pwd
        raise ConfigError(f"{self.users_file}: no password for {name!r}; run `antfield keys "
                          f"init {self.root} --name {name}` to add it")


def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to a new file created mode 0600 (never world-readable, not even
    between creation and chmod), replacing ``path`` atomically."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _private_dir(path: Path) -> None:
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path, 0o700)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _fingerprint(cert: x509.Certificate) -> str:
    return cert.fingerprint(hashes.SHA256()).hex(":")


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "antfield"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _new_ca(now: dt.datetime) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = _name("antfield graph CA")
    cert = (
        x509.CertificateBuilder().subject_name(name).issuer_name(name)
        .public_key(key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                     content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False,
                                     encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                       critical=False)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def _new_leaf(name: str, ca_key: ec.EllipticCurvePrivateKey, ca: x509.Certificate,
              now: dt.datetime) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder().subject_name(_name(name)).issuer_name(ca.subject)
        .public_key(key.public_key()).serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                     crl_sign=False, content_commitment=False,
                                     key_encipherment=False, data_encipherment=False,
                                     key_agreement=False, encipher_only=False,
                                     decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                              ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        .add_extension(x509.SubjectAlternativeName([
            x509.DNSName(name.replace("_", "-")),
            x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
        ]), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                       critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    return key, cert


def _read_users(path: Path) -> dict[str, str]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read the password dictionary: {err}") from None
    users: dict[str, str] = {}
    for line in text.splitlines():
        user, sep, pwd = line.partition(":")
        if sep and user:
            users[user] = pwd
    return users


def check_subject(name: str) -> str:
    if not SUBJECT_RE.match(name):
        raise ConfigError(f"subject name {name!r}: must be letters, digits and underscores, "
                          "not starting with a digit (a node's name)")
    return name


def init_keys(root: Path, names: Iterable[str]) -> KeyFolder:
    """Create ``root`` (or add to it): the CA if it has none, then a certificate, key and
    password for every name that has none yet. Existing files are never replaced."""
    wanted = [check_subject(n) for n in dict.fromkeys(names)]
    now = dt.datetime.now(dt.UTC)
    try:
        _private_dir(root)
        _private_dir(root / CERTS)
    except OSError as err:
        raise ConfigError(f"{root}: cannot create the key folder: {err}") from None
    ca_cert_path, ca_key_path = root / CA_CERT, root / CA_KEY
    if ca_cert_path.exists() != ca_key_path.exists():
        raise ConfigError(f"{root}: has one of {CA_CERT} and {CA_KEY} but not the other; "
                          "restore it, or start a new folder")
    if ca_cert_path.exists():
        ca_key, ca = _load_ca(root)
    else:
        ca_key, ca = _new_ca(now)
        _write_private(ca_key_path, _key_pem(ca_key))
        _write_private(ca_cert_path, ca.public_bytes(serialization.Encoding.PEM))
    users = _read_users(root / USERS)
    manifest = _read_manifest(root)
    for name in wanted:
        cert_path, key_path = root / CERTS / f"{name}.pem", root / CERTS / f"{name}.key"
        if not (cert_path.exists() and key_path.exists()):
            key, cert = _new_leaf(name, ca_key, ca, now)
            _write_private(key_path, _key_pem(key))
            _write_private(cert_path, cert.public_bytes(serialization.Encoding.PEM))
            manifest[name] = now.isoformat(timespec="seconds")
        if name not in users:
            users[name] = secrets.token_urlsafe(24)
    _write_private(root / USERS, "".join(f"{u}:{p}\n" for u, p in users.items()).encode())
    _write_private(root / MANIFEST, json.dumps(
        {"ca": _fingerprint(ca), "subjects": manifest}, indent=1).encode())
    return load_keys(root)


def _load_ca(root: Path) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    try:
        key = serialization.load_pem_private_key((root / CA_KEY).read_bytes(), password=None)
        cert = x509.load_pem_x509_certificate((root / CA_CERT).read_bytes())
    except (OSError, ValueError, TypeError) as err:
        raise ConfigError(f"{root}: cannot read the CA ({CA_CERT}, {CA_KEY}): {err}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ConfigError(f"{root / CA_KEY}: not an ECDSA key (made by `antfield keys init`?)")
    return key, cert


def _read_manifest(root: Path) -> dict[str, str]:
    try:
        data = json.loads((root / MANIFEST).read_text(encoding="utf-8"))
        subjects = data.get("subjects", {})
        return {str(k): str(v) for k, v in subjects.items()}
    except (OSError, ValueError, AttributeError):
        return {}


def load_keys(root: Path) -> KeyFolder:
    """The key folder at ``root``; ConfigError (with the command that makes one) when it
    is missing or incomplete."""
    if not (root / CA_CERT).is_file():
        raise ConfigError(f"{root}: no key folder ({CA_CERT} missing); create it with "
                          f"`antfield keys init {root} --launch FILE`")
    subjects: dict[str, SubjectKeys] = {}
    for cert_path in sorted((root / CERTS).glob("*.pem")):
        key_path = cert_path.with_suffix(".key")
        if not key_path.is_file():
            continue
        try:
            cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        except (OSError, ValueError) as err:
            raise ConfigError(f"{cert_path}: not a PEM certificate: {err}") from None
        subjects[cert_path.stem] = SubjectKeys(cert_path.stem, cert_path, key_path,
                                               _fingerprint(cert))
    return KeyFolder(root=root, ca_certificate=root / CA_CERT, users_file=root / USERS,
                     subjects=subjects, created=_read_manifest(root))


def describe(folder: KeyFolder) -> list[str]:
    """Lines for ``antfield keys show``: files, modes and fingerprints, never a secret."""
    def mode(p: Path) -> str:
        try:
            return oct(p.stat().st_mode & 0o777)[2:]
        except OSError:
            return "---"

    users = set(_read_users(folder.users_file))
    lines = [f"{folder.root}: CA {folder.ca_certificate.name} (mode {mode(folder.ca_certificate)}"
             f"), password dictionary {folder.users_file.name} "
             f"(mode {mode(folder.users_file)}, {len(users)} users)"]
    for s in folder.subjects.values():
        lines.append(f"  {s.name:<16} cert {s.certificate.relative_to(folder.root)} "
                     f"(mode {mode(s.certificate)}), key mode {mode(s.private_key)}, "
                     f"password {'yes' if s.name in users else 'MISSING'}, "
                     f"sha256 {s.fingerprint_sha256[:23]}..., "
                     f"created {folder.created.get(s.name, '?')}")
    return lines
