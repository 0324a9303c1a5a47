"""MAVLink 2 signing keys as files: make one, read one, never leave one readable by others.

A MAVLink 2 signing key is a 32-byte secret shared by the vehicle and the ground side
(the MAVLink "Message signing" guide; ArduPilot takes it with SETUP_SIGNING and keeps
it in its storage). antfield keeps it as 64 hex digits and a newline in a file only its
owner may read (mode 0600, as OpenSSH insists of a private key), ``mavlink.key`` in a
key folder (``antfield keys init DIR``). The secret comes from :mod:`secrets`, the
operating system's random source.

- :func:`write_signing_key` makes ``DIR/mavlink.key`` and refuses to replace one that
  exists. The file appears whole or not at all: it is written under a temporary name
  and hard-linked into place, so two processes making the same key (the demo's rover
  and bridge start together) cannot both win or read half a file.
- :func:`load_signing_key` reads a key file; a missing file, a file others can read,
  and a file that is not 32 bytes of hex are each a :class:`SigningKeyError` naming
  the file and what to do.
- :func:`load_or_create_signing_key` is both: the key in the file, made first if there
  is none (a run-local key for the demo).
- :func:`key_from_params` is the one reading of the nodes' ``signing_key``,
  ``signing_key_file`` and ``run_key_dir`` parameters (the bridge and the simulated
  rover share it).

Nothing here logs or prints a key.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import stat
from pathlib import Path

from stack.errors import ConfigError

KEY_FILE_NAME = "mavlink.key"
"""The key's file name in a key folder."""
KEY_BYTES = 32
"""A MAVLink 2 secret key is 32 bytes (SETUP_SIGNING.secret_key)."""
FILE_MODE = 0o600
DIR_MODE = 0o700


class SigningKeyError(ConfigError):
    """A signing key file is missing, exists already, is readable by others or is not a key."""

    def __init__(self, path: Path, problem: str, hint: str) -> None:
        self.path = Path(path)
        super().__init__(f"signing key {self.path}: {problem}; {hint}")


class SigningKeyMissing(SigningKeyError):
    """No key file at the path."""


class SigningKeyExists(SigningKeyError):
    """A key file is there already (it is never overwritten)."""


class SigningKeyInsecure(SigningKeyError):
    """The key file (or what is at its path) may be read or changed by others."""


class SigningKeyMalformed(SigningKeyError):
    """The file's content is not 32 bytes written as 64 hex digits."""


def generate_signing_key() -> bytes:
    """A fresh 32-byte secret from the operating system's random source."""
    return secrets.token_bytes(KEY_BYTES)


def write_signing_key(directory: Path) -> Path:
    """Write a new key to ``directory/mavlink.key`` (mode 0600) and return that path.

    The folder is made (mode 0700) if missing. An existing key file is never replaced:
    :class:`SigningKeyExists`."""
    return _create_key_file(Path(directory) / KEY_FILE_NAME, generate_signing_key())


def load_signing_key(path: Path) -> bytes:
    """The 32-byte key in ``path`` (64 hex digits; whitespace around them is ignored).

    :class:`SigningKeyMissing` when there is no such file, :class:`SigningKeyInsecure`
    when it is not a regular file (a link, a folder) or group or others may access it,
    :class:`SigningKeyMalformed` when it is not 32 bytes of hex."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        raise SigningKeyMissing(path, "no such file",
                                "make one with `antfield keys init DIR`") from None
    except OSError as err:
        raise SigningKeyInsecure(path, f"cannot be opened ({err.strerror})",
                                 "give a regular key file, not a link") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise SigningKeyInsecure(path, "is not a regular file", "give the key file")
    with os.fdopen(fd, "rb") as f:
        if st.st_mode & 0o077:
            raise SigningKeyInsecure(
                path, f"mode {stat.S_IMODE(st.st_mode):04o} lets others read it",
                f"chmod 600 {path} (a key others could read signs for them too)")
        raw = f.read(4 * KEY_BYTES + 1)
    return _parse(path, raw)


def load_or_create_signing_key(path: Path) -> bytes:
    """The key in ``path``, written there first (as :func:`write_signing_key` does) when
    there is no file. Safe when several processes call it at once: one writes, all
    read the same key."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        with contextlib.suppress(SigningKeyExists):
            _create_key_file(path, generate_signing_key())
    return load_signing_key(path)


def signing_key_from_text(text: str) -> bytes:
    """A 32-byte signing key from 64 hex digits, or the SHA-256 of a passphrase
    (as MAVProxy's ``signing setup PASSPHRASE`` does)."""
    t = text.strip()
    if len(t) == 2 * KEY_BYTES:
        with contextlib.suppress(ValueError):
            return bytes.fromhex(t)
    return hashlib.sha256(t.encode()).digest()


def key_from_params(node: str, text: str | None, file: str | None,
                    run_key_dir: str | None) -> bytes | None:
    """The key a node's parameters name: ``file`` (a key file, read), else ``text`` (hex
    or passphrase), else ``run_key_dir``'s ``mavlink.key`` (made first when missing: a
    run-local key), else None (unsigned). ``file`` and ``text`` together are an error."""
    if text and file:
        raise ConfigError(f"node {node}: give signing_key or signing_key_file, not both")
    if file:
        return load_signing_key(Path(file))
    if text:
        return signing_key_from_text(text)
    if run_key_dir:
        return load_or_create_signing_key(Path(run_key_dir) / KEY_FILE_NAME)
    return None


def _parse(path: Path, raw: bytes) -> bytes:
    text = raw.strip()
    if len(text) != 2 * KEY_BYTES:
        raise SigningKeyMalformed(
            path, f"holds {len(text)} characters, not the {2 * KEY_BYTES} hex digits of a "
            f"{KEY_BYTES}-byte key", "make a new one with `antfield keys init DIR`")
    try:
        return bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        raise SigningKeyMalformed(path, "is not hexadecimal",
                                  "make a new one with `antfield keys init DIR`") from None


def _create_key_file(path: Path, key: bytes) -> Path:
    """Write ``key`` to ``path`` as hex, mode 0600, appearing atomically; never replaces."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(key)}")
    folder = path.parent
    try:
        folder.mkdir(mode=DIR_MODE, parents=True, exist_ok=True)
    except OSError as err:
        raise SigningKeyError(path, f"cannot make its folder ({err.strerror})",
                              "choose a folder you can write") from None
    if path.exists() or path.is_symlink():
        raise SigningKeyExists(path, "exists already, not overwriting",
                               "remove it first to make a new key")
    tmp = folder / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, FILE_MODE)
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), FILE_MODE)  # whatever the umask
            f.write(key.hex().encode("ascii") + b"\n")
            f.flush()
            os.fsync(f.fileno())
        os.link(tmp, path)  # fails if path exists: no overwrite, no half-written key
    except FileExistsError:
        raise SigningKeyExists(path, "exists already, not overwriting",
                               "remove it first to make a new key") from None
    except OSError as err:
        raise SigningKeyError(path, f"cannot be written ({err.strerror})",
                              "choose a folder you can write") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
    return path
