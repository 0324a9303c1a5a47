"""One precedence rule for the Zenoh configuration: ``--zenoh-config`` > ``ZENOH_CONFIG``
> the launch file's ``zenoh:`` > defaults; a missing or broken file is one line and exit
2 before anything starts, from every command that joins a graph."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stack.errors import ConfigError
from stack.launch.sessions import graph_sessions
from stack.launch.spec import load_launch
from stack.transport.config import (
    ZENOH_CONFIG_ENV,
    TransportConfig,
    config_file,
    transport_config_from_argv,
)
from stack.transport.hubs import HUBS_ENV

ROOT = Path(__file__).resolve().parents[2]


def _file(tmp_path: Path, name: str, mode: str) -> Path:
    p = tmp_path / name
    p.write_text(f'{{ mode: "{mode}", scouting: {{ multicast: {{ enabled: false }} }} }}\n')
    return p


def _mode(tc: TransportConfig) -> str:
    return str(json.loads(tc.to_zenoh().get_json("mode")))


def test_flag_beats_env_beats_launch_file() -> None:
    flag, env, launch = Path("/f.json5"), "/e.json5", Path("/l.json5")
    assert config_file(flag, {ZENOH_CONFIG_ENV: env}, launch) == (flag, "--zenoh-config")
    assert config_file(None, {ZENOH_CONFIG_ENV: env}, launch) == (Path(env), ZENOH_CONFIG_ENV)
    assert config_file(None, {}, launch) == (launch, "zenoh.config")
    assert config_file(None, {}, None) is None


def test_env_file_is_used_and_the_flag_overrides_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ZENOH_CONFIG_ENV, str(_file(tmp_path, "env.json5", "client")))
    tc = transport_config_from_argv([])
    assert tc.zenoh_config_source == ZENOH_CONFIG_ENV and _mode(tc) == "client"
    tc = transport_config_from_argv(["--zenoh-config", str(_file(tmp_path, "f.json5", "peer"))])
    assert tc.zenoh_config_source == "--zenoh-config" and _mode(tc) == "peer"
    tc = transport_config_from_argv(["--mode", "peer"])  # a flag beats the env file's key
    assert _mode(tc) == "peer"


def test_missing_or_broken_file_is_a_config_error_naming_its_source(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ZENOH_CONFIG_ENV, str(tmp_path / "nope.json5"))
    with pytest.raises(ConfigError, match=r"ZENOH_CONFIG=.*nope.json5: no such file"):
        transport_config_from_argv([])
    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: ")
    with pytest.raises(ConfigError, match=r"--zenoh-config .*broken.json5: not a valid Zenoh"):
        transport_config_from_argv(["--zenoh-config", str(broken)])


def test_launch_file_zenoh_section_reaches_hub_and_nodes(tmp_path: Path) -> None:
    base = _file(tmp_path, "graph.json5", "peer")
    launch_file = tmp_path / "g.yaml"
    launch_file.write_text(
        "nodes: [{name: rover, type: rover}]\n"
        "zenoh: {mode: client, listen: [tcp/127.0.0.1:0], config: graph.json5}\n")
    launch = load_launch(launch_file)
    s = graph_sessions(launch, "tcp/127.0.0.1:7999", None, environ={})
    args = s.args("rover")
    assert args[args.index("--mode") + 1] == "client"
    assert args[args.index("--connect") + 1] == "tcp/127.0.0.1:7999"
    assert Path(args[args.index("--zenoh-config") + 1]) == base.resolve()
    hub = s.hub_config
    assert isinstance(hub, TransportConfig)
    assert hub.listen == ("tcp/127.0.0.1:7999", "tcp/127.0.0.1:0")
    assert hub.zenoh_config == tmp_path / "graph.json5"
    # the launcher's flag (or ZENOH_CONFIG) takes the place of the file's config
    other = _file(tmp_path, "other.json5", "peer")
    s = graph_sessions(launch, "tcp/127.0.0.1:7999", None, zenoh_config=other, environ={})
    args = s.args("rover")
    assert Path(args[args.index("--zenoh-config") + 1]) == other.resolve()


def _cli(argv: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("how", ["flag", "env", "launch_file"])
def test_launch_with_a_missing_config_exits_2_before_anything_starts(
        tmp_path: Path, how: str) -> None:
    runtime = tmp_path / "runtime"
    env = {**os.environ, HUBS_ENV: str(runtime)}
    env.pop(ZENOH_CONFIG_ENV, None)
    launch = ROOT / "scenarios/launch/demo.yaml"
    argv = ["launch", str(launch), "--quiet", "--no-record", "--out", str(tmp_path / "out")]
    if how == "flag":
        argv += ["--zenoh-config", "/nonexistent.json5"]
    elif how == "env":
        env[ZENOH_CONFIG_ENV] = "/nonexistent.json5"
    else:
        text = launch.read_text().replace("namespace: demo\n",
                                          "namespace: demo\nzenoh: {config: /nonexistent.json5}\n")
        launch = tmp_path / "demo.yaml"
        launch.write_text(text.replace("$(dirname)", str(ROOT / "scenarios/launch")))
        argv[1] = str(launch)
    done = _cli(argv, env, ROOT)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "/nonexistent.json5: no such file" in lines[0], done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert not (tmp_path / "out").exists()
    assert not runtime.exists() or not any(runtime.glob("hub-*.json"))


@pytest.mark.parametrize("command", [["topic", "list"], ["graph"], ["clock", "status"],
                                     ["node", "rover"], ["record", "-o", "x.mcap"],
                                     ["view"]])
def test_every_graph_command_refuses_a_missing_zenoh_config(
        tmp_path: Path, command: list[str]) -> None:
    env = {**os.environ, ZENOH_CONFIG_ENV: str(tmp_path / "missing.json5"),
           HUBS_ENV: str(tmp_path / "runtime")}
    done = _cli(command, env, tmp_path)
    assert done.returncode == 2, (done.returncode, done.stderr[-500:])
    assert "missing.json5: no such file" in done.stderr
    assert "Traceback" not in done.stderr
