"""``antfield keys``: a CA and one certificate and password per subject, files 0600,
re-running adds what is missing and keeps what is there, ``show`` prints no secret."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from stack.errors import ConfigError
from stack.security.keys import CA_CERT, CERTS, USERS, init_keys, load_keys
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_init_makes_a_ca_and_one_signed_certificate_per_subject(tmp_path: Path) -> None:
    folder = init_keys(tmp_path / "k", ["planner", "rover"])
    ca = x509.load_pem_x509_certificate(folder.ca_certificate.read_bytes())
    ca_key = ca.public_key()
    assert isinstance(ca_key, ec.EllipticCurvePublicKey)
    for name in ("planner", "rover"):
        s = folder.subject(name)
        cert = x509.load_pem_x509_certificate(s.certificate.read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        cert.verify_directly_issued_by(ca)  # raises if not signed by the CA
        assert len(folder.password(name)) >= 24
    assert folder.password("planner") != folder.password("rover")
    files = [p for p in (tmp_path / "k").rglob("*") if p.is_file()]
    assert files and all(_mode(p) == 0o600 for p in files), [(p, oct(_mode(p))) for p in files]
    assert _mode(tmp_path / "k") == 0o700 and _mode(tmp_path / "k" / CERTS) == 0o700


def test_init_again_keeps_the_ca_and_adds_missing_subjects(tmp_path: Path) -> None:
    first = init_keys(tmp_path, ["planner"])
    ca_before = (tmp_path / CA_CERT).read_bytes()
    pwd_before = first.password("planner")
    again = init_keys(tmp_path, ["planner", "controller"])
    assert (tmp_path / CA_CERT).read_bytes() == ca_before
    assert again.password("planner") == pwd_before
    fingerprint = first.subjects["planner"].fingerprint_sha256
    assert again.subjects["planner"].fingerprint_sha256 == fingerprint
    assert set(again.subjects) == {"planner", "controller"}


def test_a_missing_subject_or_folder_says_how_to_make_it(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="antfield keys init"):
        load_keys(tmp_path / "none")
    folder = init_keys(tmp_path, ["planner"])
    with pytest.raises(ConfigError, match=r"no certificate for 'rover'.*--name rover"):
        folder.subject("rover")
    with pytest.raises(ConfigError, match="subject name"):
        init_keys(tmp_path, ["bad:name"])


def test_cli_init_and_show_list_subjects_without_a_secret(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    launch = ROOT / "scenarios/launch/demo_secure.yaml"
    assert main(["keys", "init", str(tmp_path), "--launch", str(launch)]) == 0
    init_out = capsys.readouterr().out
    assert main(["keys", "show", str(tmp_path)]) == 0
    show_out = capsys.readouterr().out
    for name in ("sensor_sim", "rover", "planner", "controller", "launch", "recorder", "tools"):
        assert f"  {name} " in show_out
    secrets = [line.split(":", 1)[1] for line in (tmp_path / USERS).read_text().splitlines()]
    keys = [p.read_text() for p in (tmp_path / CERTS).glob("*.key")]
    for text in (init_out, show_out):
        assert "PRIVATE KEY" not in text
        assert not any(s in text for s in secrets)
        assert not any(k.splitlines()[1] in text for k in keys)
    assert (tmp_path / "tools.json5").is_file() and _mode(tmp_path / "tools.json5") == 0o600
    assert (tmp_path / "mavlink.key").is_file() and _mode(tmp_path / "mavlink.key") == 0o600


def test_cli_show_of_no_folder_is_one_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["keys", "show", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "antfield keys init" in err[0]


def test_a_password_given_as_cfg_is_redacted_from_the_recording_metadata() -> None:
    from stack.recording.recorder import version_metadata

    argv = ["--name", "r", "--cfg", "transport/auth/usrpwd/password:hunter2",
            "--cfg=transport/link/tls/listen_private_key:/k/a.key", "--cfg", "mode:peer"]
    meta = json.loads(version_metadata(argv)["argv"])
    assert "hunter2" not in json.dumps(meta) and "/k/a.key" not in json.dumps(meta)
    assert "transport/auth/usrpwd/password:<redacted>" in meta
    assert "mode:peer" in meta
