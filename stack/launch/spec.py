"""Launch files: one YAML file describes the whole process graph.

Shape (every key checked; unknown keys are errors naming the file and field)::

    name: demo
    description: what this graph does
    args:                            # declared arguments, overridden by name:=value
      scenario: {default: scenarios/dynamic.yaml, description: world to drive in}
    include:                         # other launch files, their nodes appended
      - {file: $(dirname)/common.yaml, args: {speed: 2}}
    namespace: demo                  # key layout antfield/<namespace>/<topic>
    use_sim_time: true               # every node follows the clock topic
    speed: 4                         # real-time factor of the clock master
    zenoh: {mode: peer, connect: [], listen: [], config: null}
    security: {enabled: false, keys: DIR, tls: true, usrpwd: true, access_control: true}
    nodes:
      - name: planner
        type: planner                # a registered node type, or module: pkg.mod
        params: {planner: iaco}
        params_file: params/planner.yaml
        remap: {path: global_path}
        env: {OMP_NUM_THREADS: "1"}
        respawn: {policy: on-failure, max_restarts: 3, delay_s: 0.5, backoff: 2.0}
        required: false
        optional_inputs: [goal]
        nice: 0                      # niceness, as nice(1)
        realtime: 0                  # SCHED_FIFO priority 1-98 (0: normal scheduling)
        zenoh: {mode: client, connect: [tcp/10.0.0.2:7447]}  # behind a router, not the hub
    record: {enabled: true, path: runs/demo.mcap, topics: [], exclude: [],
             required: false, respawn: {policy: on-failure, max_restarts: 5},
             zenoh: {mode: client, connect: [tcp/10.0.0.2:7447]}}
    foxglove: false

Substitutions, as in ROS 2 launch: ``$(arg NAME)``, ``$(env NAME default)`` and
``$(dirname)`` (the folder of the file being read). A value that is exactly one
``$(arg ...)`` takes the argument's type (``speed:=4`` is the number 4).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from stack.errors import ConfigError
from stack.maps._validate import safe_load as safe_load_yaml

NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
SUBST_RE = re.compile(r"\$\((arg|env|dirname)(?:\s+([^)\s]+))?(?:\s+([^)]*))?\)")
MAX_INCLUDE_DEPTH = 8


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Respawn(_Strict):
    """When a node that exited is started again: never, on-failure (exit code != 0), always."""

    policy: Literal["never", "on-failure", "always"] = "never"
    max_restarts: int = Field(3, ge=0)
    delay_s: float = Field(0.5, ge=0.0)
    backoff: float = Field(2.0, ge=1.0)
    max_delay_s: float = Field(10.0, ge=0.0)

    def delay_for(self, restart: int) -> float:
        """Delay before restart number ``restart`` (0-based), growing by ``backoff``."""
        return float(min(self.delay_s * self.backoff**restart, self.max_delay_s))


class ArgSpec(_Strict):
    default: str | int | float | bool | None = None
    description: str = ""
    choices: list[str | int | float | bool] | None = None


class Include(_Strict):
    file: str
    args: dict[str, str | int | float | bool] = {}


class ZenohSpec(_Strict):
    """How the graph's sessions are configured (the precedence rule is
    :mod:`stack.transport.config`'s: flags > ``ZENOH_CONFIG`` > this section > defaults).

    ``config`` is a Zenoh JSON5 file, the base of the hub's and every node's session
    (relative paths from the working folder, else from the launch file's folder);
    ``mode`` is the nodes' session mode (the hub, a peer, routes for clients too);
    ``listen`` adds endpoints the hub listens on (so tools on other hosts reach the
    graph) and ``connect`` endpoints it connects to (a router). Empty lists: the hub's
    own loopback endpoint only, multicast scouting off."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = []
    listen: list[str] = []
    config: str | None = None


class PlacementSpec(_Strict):
    """Where one process joins the bus instead of through the launcher's hub: its own
    session ``mode`` (default: the file's ``zenoh.mode``) and the endpoints it connects
    to, typically the Zenoh router of the host it runs on (``antfield router``,
    docs/routers.md). A client connects to those only, so a node behind a router talks to
    the rest of the graph through that router. Empty ``connect``: the hub."""

    mode: Literal["peer", "client"] | None = None
    connect: list[str] = []


class SecuritySpec(_Strict):
    """Authentication, encryption and access control for every session of the graph,
    from Zenoh's own mechanisms (docs/security.md); off by default.

    ``keys`` is a folder made by ``antfield keys init DIR --launch FILE``: a CA and one
    certificate and password per node. ``tls``: every link is TLS with mutual
    authentication (each end shows a certificate signed by the CA; endpoints become
    ``tls/...``). ``usrpwd``: Zenoh's user-password authentication on every link too.
    ``access_control``: Zenoh's access-control rules, generated from the graph (each node
    may publish its outputs and subscribe to its inputs; the recorder and tools read),
    everything else denied; it needs ``tls``, because a subject is matched by its
    certificate's common name (Zenoh knows a link's username only on the end that
    accepted it, and every session of a peer graph both accepts and connects)."""

    enabled: bool = False
    keys: str | None = None
    tls: bool = True
    usrpwd: bool = True
    access_control: bool = True

    @model_validator(mode="after")
    def _coherent(self) -> SecuritySpec:
        if not self.enabled:
            return self
        if not self.keys:
            raise ValueError("security is enabled but names no key folder: set keys: DIR "
                             "(create it with `antfield keys init DIR --launch FILE`)")
        if not (self.tls or self.usrpwd):
            raise ValueError("security is enabled with neither tls nor usrpwd: turn one on")
        if self.access_control and not self.tls:
            raise ValueError("access_control needs tls: subjects are matched by certificate "
                             "common name; set tls: true or access_control: false")
        return self


class RecordSpec(_Strict):
    """What the recorder writes, and what the launcher does when it dies: the recorder is
    supervised like a node. On its death the launcher says so at once and restarts it by
    ``respawn`` into the next split file of the same recording (the gap goes into that
    file's metadata and the run summary); with ``required`` the graph stops instead. A
    recording that failed (a full disk, restarts used up) makes the launcher exit non-zero."""

    enabled: bool = True
    path: str = "runs/{name}-{time}.mcap"
    topics: list[str] = []
    regex: list[str] = []
    exclude: list[str] = []
    max_size_mb: float | None = Field(None, gt=0)
    max_duration_s: float | None = Field(None, gt=0)
    nice: int = Field(0, ge=-20, le=19)
    """The recorder's scheduling niceness. Not raised by default: a recorder slowed down
    by it drains its links later, and reliable (BLOCK) topics then hold up their
    publishers; at nice 5 the demo's controller jitter p99 went from 2.5-3.0 ms to
    6.3-10.4 ms."""
    required: bool = False
    """Stop the graph when the recorder dies or its recording fails (instead of restarting
    it and going on without the gap)."""
    respawn: Respawn = Respawn(policy="on-failure", max_restarts=5, delay_s=0.0)
    """When a recorder that died is started again, into the next split file. Not after a
    full disk (exit 3: it would fail again), nor with ``required``."""
    zenoh: PlacementSpec | None = None
    """The recorder behind a router (as a node's ``zenoh:``); None: through the hub."""
    profile: Literal["foxglove", "json", "ros2"] = "foxglove"
    """How topics are written (``antfield record --profile``, the names of
    ``stack.recording.profiles.PROFILES``, which a test holds equal): ``foxglove``,
    ``json``, or ``ros2`` (an MCAP rosbag2 reads; docs/recording.md)."""


class NodeSpec(_Strict):
    name: str
    type: str | None = None
    module: str | None = None
    namespace: str | None = None
    params: dict[str, Any] = {}
    params_file: str | None = None
    remap: dict[str, str] = {}
    env: dict[str, str] = {}
    respawn: Respawn = Respawn()
    required: bool = False
    optional_inputs: list[str] = []
    args: list[str] = []
    nice: int = Field(0, ge=-20, le=19)
    """Scheduling niceness (as ``nice(1)``): positive yields the CPU to the other nodes;
    negative needs the privilege to raise priority, and is refused with a warning
    without it. A node that subscribes to reliable topics slows their publishers down
    when it falls behind: measure before lowering a subscriber's priority."""
    realtime: int = Field(0, ge=0, le=98)
    """``SCHED_FIFO`` priority (1-98; 0 is normal scheduling), for a node whose period
    matters more than anyone's throughput: the controller. Needs ``CAP_SYS_NICE`` (root)
    or an ``RLIMIT_RTPRIO``; without it the node warns and runs at normal priority."""
    zenoh: PlacementSpec | None = None
    """This node behind a router (:class:`PlacementSpec`); None: through the hub."""

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not NAME_RE.match(v):
            raise ValueError("must be letters, digits and underscores, not starting with a digit")
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> NodeSpec:
        if (self.type is None) == (self.module is None):
            raise ValueError("give exactly one of 'type' (a registered node) or 'module'")
        return self


class LaunchFile(_Strict):
    name: str = "graph"
    description: str = ""
    args: dict[str, ArgSpec] = {}
    include: list[Include] = []
    namespace: str = "main"
    use_sim_time: bool = False
    speed: float = Field(1.0, gt=0.0)
    zenoh: ZenohSpec = ZenohSpec()
    security: SecuritySpec = SecuritySpec()
    nodes: list[NodeSpec] = []
    record: RecordSpec | None = None
    foxglove: bool = False

    @field_validator("namespace")
    @classmethod
    def _ns(cls, v: str) -> str:
        if not NAME_RE.match(v):
            raise ValueError("must be letters, digits and underscores")
        return v


class ResolvedLaunch(BaseModel):
    """A launch file with arguments substituted and includes merged."""

    model_config = ConfigDict(frozen=True)

    spec: LaunchFile
    source: Path
    args: dict[str, Any]
    files: list[Path]
    node_sources: dict[str, Path]


def _field(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


def _validation_error(path: Path, err: ValidationError) -> ConfigError:
    first = err.errors()[0]
    more = f" (and {err.error_count() - 1} more)" if err.error_count() > 1 else ""
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    return ConfigError(f"{path}: {_field(first['loc'])}: {msg}{more}")


def parse_overrides(items: list[str]) -> dict[str, str]:
    """``name:=value`` pairs from the command line."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not NAME_RE.match(name):
            raise ConfigError(f"argument {item!r}: expected name:=value, e.g. speed:=2")
        out[name] = value
    return out


def _typed(text: str) -> Any:
    try:
        return yaml.safe_load(text) if text != "" else ""
    except yaml.YAMLError:
        return text


def _substitute(value: Any, args: dict[str, Any], path: Path, where: str) -> Any:
    if isinstance(value, dict):
        return {
            k: _substitute(v, args, path, f"{where}.{k}" if where else k) for k, v in value.items()
        }
    if isinstance(value, list):
        return [_substitute(v, args, path, f"{where}[{i}]") for i, v in enumerate(value)]
    if not isinstance(value, str) or "$(" not in value:
        return value

    def one(m: re.Match[str]) -> str:
        kind, name, default = m.group(1), m.group(2), m.group(3)
        if kind == "dirname":
            return str(path.parent)
        if kind == "env":
            if name is None:
                raise ConfigError(f"{path}: {where}: $(env) needs a variable name")
            got = os.environ.get(name, default)
            if got is None:
                raise ConfigError(f"{path}: {where}: environment variable {name} is not set "
                                  "and has no default")
            return got
        if name not in args:
            raise ConfigError(f"{path}: {where}: $(arg {name}) is not a declared argument "
                              f"(declared: {', '.join(sorted(args)) or 'none'})")
        if args[name] is None:
            raise ConfigError(
                f"{path}: {where}: argument {name} has no default; give {name}:=VALUE"
            )
        return str(args[name])

    whole = SUBST_RE.fullmatch(value.strip())
    if whole and whole.group(1) == "arg":
        one(whole)
        return args[str(whole.group(2))]
    return SUBST_RE.sub(one, value)


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such launch file") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a launch file: byte {err.start} is not UTF-8 text "
                          "(a launch file is YAML)") from None
    except ValueError as err:  # a NUL in the path (an include's file: from the YAML)
        raise ConfigError(f"{path!r}: cannot read: {err}") from None
    try:
        data = safe_load_yaml(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}{line}: not valid YAML: {getattr(err, 'problem', err)}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a launch file is a mapping of keys (name, args, nodes, ...)")
    return data


def load_launch(
    path: str | Path, overrides: dict[str, Any] | None = None, _depth: int = 0
) -> ResolvedLaunch:
    """Read, substitute and validate a launch file and its includes."""
    p = Path(path)
    if _depth > MAX_INCLUDE_DEPTH:
        raise ConfigError(f"{p}: includes nested deeper than {MAX_INCLUDE_DEPTH} (a cycle?)")
    raw = _read_yaml(p)
    args = raw.get("args") or {}
    if not isinstance(args, dict):
        raise ConfigError(f"{p}: args: expected a mapping of argument names to defaults or "
                          f"{{default: ..., description: ...}}, got a {type(args).__name__}")
    try:
        declared = {k: ArgSpec.model_validate(v if isinstance(v, dict) else {"default": v})
                    for k, v in args.items()}
    except ValidationError as err:
        raise _validation_error(p, err) from None
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(declared))
    if unknown and _depth == 0:
        raise ConfigError(f"{p}: unknown argument(s) {', '.join(unknown)}; declared: "
                          f"{', '.join(sorted(declared)) or 'none'} (see --show-args)")
    values: dict[str, Any] = {}
    for name, arg in declared.items():
        value = overrides.get(name, arg.default)
        if isinstance(value, str) and name in overrides:
            value = _typed(value)
        if arg.choices is not None and value not in arg.choices:
            raise ConfigError(f"{p}: argument {name}={value!r} is not one of {arg.choices}")
        values[name] = value
    body = {k: v for k, v in raw.items() if k != "args"}
    body = _substitute(body, values, p, "")
    body["args"] = {k: v.model_dump() for k, v in declared.items()}
    try:
        spec = LaunchFile.model_validate(body)
    except ValidationError as err:
        raise _validation_error(p, err) from None
    nodes = list(spec.nodes)
    files = [p]
    node_sources = {n.name: p for n in nodes}
    for i, inc in enumerate(spec.include):
        inc_path = Path(inc.file)
        if not inc_path.is_absolute():
            inc_path = (p.parent / inc_path) if not inc_path.exists() else inc_path
        try:
            sub = load_launch(inc_path, dict(inc.args), _depth + 1)
        except ConfigError as err:
            raise ConfigError(f"{p}: include[{i}]: {err}") from None
        nodes.extend(sub.spec.nodes)
        files.extend(sub.files)
        node_sources.update(sub.node_sources)
    if not nodes and _depth == 0:
        raise ConfigError(f"{p}: no nodes: a launch file lists its nodes under 'nodes:' "
                          "(or includes a file that does)")
    names = [n.name for n in nodes]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{p}: node name(s) used twice: {', '.join(dup)}")
    merged = spec.model_copy(update={"nodes": nodes})
    return ResolvedLaunch(spec=merged, source=p, args=values, files=files,
                          node_sources=node_sources)
