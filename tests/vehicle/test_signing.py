"""Signing key files (stack.vehicle.signing): made 0600, never overwritten, read back with
a clear error for each way a key file can be wrong, made once when many ask at once."""

from __future__ import annotations

import os
import stat
import threading
from pathlib import Path

import pytest

from stack.errors import ConfigError
from stack.vehicle.signing import (
    KEY_FILE_NAME,
    SigningKeyExists,
    SigningKeyInsecure,
    SigningKeyMalformed,
    SigningKeyMissing,
    key_from_params,
    load_or_create_signing_key,
    load_signing_key,
    signing_key_from_text,
    write_signing_key,
)


def test_write_makes_a_0600_hex_key_and_load_reads_it(tmp_path: Path) -> None:
    path = write_signing_key(tmp_path / "keys")
    assert path == tmp_path / "keys" / KEY_FILE_NAME
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) & 0o077 == 0
    text = path.read_text()
    assert len(text.strip()) == 64 and text.endswith("\n")
    key = load_signing_key(path)
    assert len(key) == 32 and key.hex() == text.strip()
    assert not [p for p in path.parent.iterdir() if p.name != KEY_FILE_NAME]  # no temp left
    other = write_signing_key(tmp_path / "other")
    assert load_signing_key(other) != key  # fresh randomness each time


def test_write_refuses_to_overwrite(tmp_path: Path) -> None:
    path = write_signing_key(tmp_path)
    before = path.read_bytes()
    with pytest.raises(SigningKeyExists, match="exists already, not overwriting"):
        write_signing_key(tmp_path)
    assert path.read_bytes() == before


def test_write_ignores_a_permissive_umask(tmp_path: Path) -> None:
    old = os.umask(0)
    try:
        path = write_signing_key(tmp_path)
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


def test_load_errors_say_what_is_wrong_and_what_to_do(tmp_path: Path) -> None:
    with pytest.raises(SigningKeyMissing, match=r"no such file; make one with `antfield keys"):
        load_signing_key(tmp_path / "none.key")
    path = write_signing_key(tmp_path)
    path.chmod(0o644)
    with pytest.raises(SigningKeyInsecure, match=r"mode 0644 lets others read it; chmod 600"):
        load_signing_key(path)
    short = tmp_path / "short.key"
    short.write_text("ab" * 16 + "\n")
    short.chmod(0o600)
    with pytest.raises(SigningKeyMalformed, match="holds 32 characters, not the 64 hex"):
        load_signing_key(short)
    nothex = tmp_path / "nothex.key"
    nothex.write_text("zz" * 32)
    nothex.chmod(0o600)
    with pytest.raises(SigningKeyMalformed, match="is not hexadecimal"):
        load_signing_key(nothex)
    link = tmp_path / "link.key"
    link.symlink_to(path)
    with pytest.raises(SigningKeyInsecure, match="not a link"):
        load_signing_key(link)
    with pytest.raises(SigningKeyInsecure, match="not a regular file"):
        load_signing_key(tmp_path)
    # every one is a configuration error: the CLI's one line and exit 2
    assert issubclass(SigningKeyMissing, ConfigError)


def test_many_processes_making_the_run_key_at_once_share_one(tmp_path: Path) -> None:
    path = tmp_path / "run" / KEY_FILE_NAME
    keys: list[bytes] = []
    errors: list[BaseException] = []
    go = threading.Barrier(8)

    def make() -> None:
        go.wait(timeout=5)
        try:
            keys.append(load_or_create_signing_key(path))
        except BaseException as err:  # pragma: no cover - the assertion shows it
            errors.append(err)

    threads = [threading.Thread(target=make) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert not errors, errors
    assert len(keys) == 8 and len(set(keys)) == 1
    assert load_signing_key(path) == keys[0]


def test_node_parameters_pick_one_key(tmp_path: Path) -> None:
    path = write_signing_key(tmp_path / "given")
    assert key_from_params("n", None, str(path), str(tmp_path / "run")) == load_signing_key(path)
    assert not (tmp_path / "run").exists()  # a given key file is never replaced by a run key
    assert key_from_params("n", "pass phrase", None, None) == signing_key_from_text("pass phrase")
    run = key_from_params("n", None, "", str(tmp_path / "run"))
    assert run == load_signing_key(tmp_path / "run" / KEY_FILE_NAME)
    assert key_from_params("n", "", "", "") is None
    with pytest.raises(ConfigError, match="not both"):
        key_from_params("n", "x", str(path), None)
    assert signing_key_from_text("ab" * 32) == bytes.fromhex("ab" * 32)
