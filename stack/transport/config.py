"""The one place that turns command-line flags into a ``zenoh.Config``
(after zenoh-python's ``examples/common/common.py``).

Defaults suit a graph of processes on one machine with no broker: every process is a
Zenoh **peer**, listens on an ephemeral ``tcp/127.0.0.1`` port and connects to the
hub endpoint ``tcp/127.0.0.1:7447`` (the launcher listens there); peers then find each
other by gossip over those links and connect directly, the one with the greater Zenoh id
dialling (``autoconnect_strategy`` ``greater-zid``: when both ends of a pair dial at
once, as Zenoh's default ``always`` has them do, the two half-open TLS links can both
be dropped and the pair stays unlinked, so nothing flows between them; peers route
nothing for each other). A peer that listens nowhere keeps ``always``, since only it
can open its links. Multicast scouting is off
(nothing leaves loopback, and tests stay isolated), ``scouting/delay`` is 0 (otherwise
a session takes 0.5 s to open), connection retries start after 50 ms, the link lease
is 1 s (a hung peer is noticed within a second; a killed one at once, by its closed
socket), and samples are timestamped.

``timestamping/enabled`` is true in every configuration built here, a ``--zenoh-config``
file's included: the bus stamps every publication with the session's HLC, and the
``zenoh.ext`` advanced publishers' caches need it (Zenoh's own default is off for peers
and clients; a file that leaves it unset, or per mode as in Zenoh's template, gets
``true``). A file or ``--cfg`` that sets it to ``false`` is a ConfigError.

One flag away:

- ``--mode client --connect tcp/ROUTER:7447`` joins a graph through a standard
  ``zenohd`` router; ``--mode router`` makes this process a router;
- ``--zenoh-config FILE`` loads a Zenoh JSON5 configuration instead of the defaults
  (``zenoh.Config.from_file`` reads JSON5 natively); other flags still apply on top;
- ``--cfg KEY:VALUE`` sets any configuration path to a JSON5 value
  (``--cfg transport/link/tx/lease:2000``; a bare word is taken as a string).

Which configuration file, and in what order settings apply (the one precedence rule,
for every command that joins a graph and for every session the launcher starts):

1. a command-line flag: ``--zenoh-config FILE``, ``--mode``, ``--connect``, ``--listen``,
   ``--cfg KEY:VALUE``;
2. the ``ZENOH_CONFIG`` environment variable (a file, as zenohd and Zenoh's own
   ``Config.from_env`` read it), when no ``--zenoh-config`` is given;
3. the launch file's ``zenoh:`` section (``config``, ``mode``, ``connect``, ``listen``),
   for ``antfield launch`` and the sessions it starts;
4. the defaults above.

The file (the first of 1-3 that names one) is the base; flags, then the launch file's
settings, apply on top of it for each key they set. A file that does not exist or does
not parse is a ConfigError naming where it came from (``ZENOH_CONFIG=...: no such
file``), raised while the flags are read, before any session opens. The launcher passes
each node the file it resolved with ``--zenoh-config`` and the launch file's settings as
flags (a secured graph: one private file per node, :func:`write_config`), so a node's
own environment cannot change them.

``--wait-for-recorder S`` (the launcher passes it to every node when it runs a recorder)
holds the session's first publication until a recorder's subscriptions have reached it,
for at most S seconds after the session opened, then warns and publishes anyway: see
:data:`stack.transport.bus.RECORDER_PRESENCE_EXPR`.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field

from stack.errors import ConfigError
from stack.transport.hubs import running_hubs

Mode = Literal["peer", "client", "router"]
MODES: tuple[Mode, ...] = ("peer", "client", "router")
HUB_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where peers connect by default, and where the launcher (or a router) listens."""
EPHEMERAL_ENDPOINT = "tcp/127.0.0.1:0"

ZENOH_CONFIG_ENV = "ZENOH_CONFIG"
"""The environment variable naming a Zenoh JSON5 configuration file (Zenoh's own)."""
TIMESTAMPING = "timestamping/enabled"
ONE_DIALS = "{peer: {to_router: 'always', to_peer: 'greater-zid'}}"
"""Of two listening peers only the one with the greater Zenoh id dials the other."""
_DEFAULTS: tuple[tuple[str, str], ...] = (
    ("scouting/multicast/enabled", "false"),
    ("scouting/delay", "0"),
    (TIMESTAMPING, "true"),
    ("connect/retry", "{period_init_ms: 50, period_max_ms: 1000, period_increase_factor: 2}"),
    ("transport/link/tx/lease", "1000"),
)


class TransportConfig(BaseModel):
    """How a process joins the bus. ``None`` endpoints mean the mode's defaults:
    peer listens on an ephemeral loopback port and connects to the hub; client only
    connects to the hub; router listens on the hub endpoint."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Mode | None = None
    """None: peer, or what the --zenoh-config file says."""
    connect: tuple[str, ...] | None = None
    listen: tuple[str, ...] | None = None
    zenoh_config: Path | None = None
    zenoh_config_source: str = "--zenoh-config"
    """Where ``zenoh_config`` came from, for errors: the flag, ``ZENOH_CONFIG`` or the
    launch file's ``zenoh.config``."""
    cfg: tuple[str, ...] = ()
    multicast_scouting: bool = False
    wait_for_recorder_s: float = Field(0.0, ge=0.0)
    """Hold the first publication until a recorder is known to the session, at most this
    long after it opened (0: publish at once)."""

    def endpoints(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """The (connect, listen) endpoints in effect, a process never connecting to itself."""
        mode = self.mode or "peer"
        if mode == "router":
            listen = self.listen if self.listen is not None else (HUB_ENDPOINT,)
            connect = self.connect if self.connect is not None else ()
        elif mode == "client":
            listen = self.listen if self.listen is not None else ()
            connect = self.connect if self.connect is not None else (HUB_ENDPOINT,)
        else:
            listen = self.listen if self.listen is not None else (EPHEMERAL_ENDPOINT,)
            connect = self.connect if self.connect is not None else (HUB_ENDPOINT,)
        return tuple(e for e in connect if e not in listen), listen

    def to_zenoh(self) -> Any:
        """The ``zenoh.Config``; ConfigError names the flag or file that is wrong."""
        return build_zenoh_config(self)


def load_config_file(path: Path, source: str = "--zenoh-config") -> Any:
    """The ``zenoh.Config`` of a JSON5 file; ConfigError naming ``source`` (the flag,
    ``ZENOH_CONFIG`` or the launch file's field) when it is missing or does not parse."""
    where = f"{source}={path}" if source == ZENOH_CONFIG_ENV else f"{source} {path}"
    try:
        if not path.is_file():
            raise ConfigError(f"{where}: no such file; give a Zenoh JSON5 configuration file")
    except (OSError, ValueError) as err:  # a NUL in the path, an unreadable folder
        raise ConfigError(f"{where}: cannot read: {err}") from None
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"{where}: not a valid Zenoh JSON5 config: {text}") from None


def config_file(flag: Path | None, environ: Mapping[str, str] | None = None,
                launch: Path | None = None,
                launch_source: str = "zenoh.config") -> tuple[Path, str] | None:
    """The configuration file in effect and where it came from, by the module's rule:
    ``--zenoh-config`` > ``ZENOH_CONFIG`` > the launch file's ``zenoh.config``; None
    for the defaults."""
    env = os.environ if environ is None else environ
    if flag is not None:
        return Path(flag), "--zenoh-config"
    if env.get(ZENOH_CONFIG_ENV):
        return Path(env[ZENOH_CONFIG_ENV]), ZENOH_CONFIG_ENV
    if launch is not None:
        return Path(launch), launch_source
    return None


def write_config(conf: Any, path: Path) -> Path:
    """Write a ``zenoh.Config`` as a JSON5 file another process opens with
    ``--zenoh-config`` (created mode 0600: it may name keys and hold a password)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(str(conf))
    return path


def build_zenoh_config(tc: TransportConfig) -> Any:
    if tc.zenoh_config is not None:
        conf: Any = load_config_file(Path(tc.zenoh_config), tc.zenoh_config_source)
    else:
        conf = zenoh.Config()
        for key, value in _DEFAULTS:
            _insert(conf, key, value, "default")
        if tc.multicast_scouting:
            _insert(conf, "scouting/multicast/enabled", "true", "--multicast-scouting")
    from_file = tc.zenoh_config is not None
    if not from_file or tc.mode is not None:
        _insert(conf, "mode", json.dumps(tc.mode or "peer"), "--mode")
    connect, listen = tc.endpoints()
    if not from_file or tc.connect is not None:
        _insert(conf, "connect/endpoints", json.dumps(list(connect)), "--connect")
    if not from_file or tc.listen is not None:
        _insert(conf, "listen/endpoints", json.dumps(list(listen)), "--listen")
    if not from_file and listen:  # one nobody can dial keeps dialling every peer itself
        _insert(conf, "scouting/gossip/autoconnect_strategy", ONE_DIALS, "default")
    for item in tc.cfg:
        key, value = parse_cfg(item)
        try:
            conf.insert_json5(key, value)
        except zenoh.ZError:
            # A bare word such as `--cfg mode:client` is meant as a string.
            _insert(conf, key, json.dumps(value), f"--cfg {item}")
    _ensure_timestamping(conf, tc)
    return conf


def _ensure_timestamping(conf: Any, tc: TransportConfig) -> None:
    """``timestamping/enabled: true`` unless a file or a flag said false."""
    enabled = json.loads(conf.get_json(TIMESTAMPING))
    if enabled is False:
        where = (f"{tc.zenoh_config_source} {tc.zenoh_config}" if tc.zenoh_config is not None
                 else "--cfg")
        raise ConfigError(
            f"{where}: {TIMESTAMPING} is false; the bus needs timestamped samples "
            "(latched topics' publisher caches): remove the setting or set it to true"
        )
    if enabled is not True:
        _insert(conf, TIMESTAMPING, "true", "default")


def parse_cfg(item: str) -> tuple[str, str]:
    """``KEY:VALUE`` split at the first colon (values such as endpoints contain colons)."""
    key, sep, value = item.partition(":")
    if not sep or not key or not value:
        raise ConfigError(f"--cfg {item!r}: expected KEY:VALUE, e.g. transport/link/tx/lease:2000")
    return key.strip(), value.strip()


def _insert(conf: Any, key: str, value: str, flag: str) -> None:
    try:
        conf.insert_json5(key, value)
    except zenoh.ZError as err:
        raise ConfigError(f"{flag}: cannot set Zenoh config {key} = {value}: {err}") from err


def add_transport_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--mode --connect --listen --zenoh-config --cfg --multicast-scouting``."""
    g = parser.add_argument_group("transport (Zenoh)")
    g.add_argument("--mode", choices=MODES, help="Zenoh session mode (default peer)")
    g.add_argument(
        "--connect",
        "-e",
        metavar="ENDPOINT",
        action="append",
        help=f"endpoint to connect to (repeatable; default {HUB_ENDPOINT})",
    )
    g.add_argument(
        "--listen",
        "-l",
        metavar="ENDPOINT",
        action="append",
        help=f"endpoint to listen on (repeatable; peer default {EPHEMERAL_ENDPOINT})",
    )
    g.add_argument(
        "--zenoh-config", metavar="FILE", type=Path,
        help=f"Zenoh JSON5 configuration file (default: ${ZENOH_CONFIG_ENV}, else built in)",
    )
    g.add_argument(
        "--cfg",
        metavar="KEY:VALUE",
        action="append",
        default=[],
        help="set a Zenoh config path to a JSON5 value, e.g. transport/link/tx/lease:2000",
    )
    g.add_argument(
        "--multicast-scouting",
        action="store_true",
        help="discover peers on the LAN by UDP multicast (off by default)",
    )
    g.add_argument(
        "--wait-for-recorder",
        metavar="S",
        type=_seconds,
        default=0.0,
        help="hold the first publication until a recorder's subscriptions have reached this "
        "session, at most S seconds after it opened (default 0: publish at once)",
    )


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0.0:  # also refuses nan
        raise argparse.ArgumentTypeError(f"expected seconds >= 0, got {text!r}")
    return value


def transport_config_from_args(args: argparse.Namespace) -> TransportConfig:
    """The TransportConfig of parsed ``add_transport_arguments`` flags. Without
    ``--connect`` (and without a Zenoh config file) a peer or client connects to the
    default hub, or, when the only running launcher's hub is elsewhere
    (:mod:`stack.transport.hubs`: 7447 was taken), to that one, so a tool finds the
    graph. Never to several: a session linked to two hubs would join their graphs
    into one (peers gossip each other's endpoints). The configuration file is
    ``--zenoh-config``, else ``ZENOH_CONFIG``; it is read here once, so a missing or
    broken one is a ConfigError before anything starts."""
    chosen = config_file(args.zenoh_config)
    if chosen is not None:
        load_config_file(*chosen)  # a missing or broken file stops here, before any session
    connect: tuple[str, ...] | None = tuple(args.connect) if args.connect else None
    if connect is None and chosen is None and args.mode != "router":
        hubs = {h.endpoint for h in running_hubs()}
        if len(hubs) == 1 and HUB_ENDPOINT not in hubs:
            connect = tuple(hubs)
    return TransportConfig(
        mode=args.mode,
        connect=connect,
        listen=tuple(args.listen) if args.listen else None,
        zenoh_config=chosen[0] if chosen else None,
        zenoh_config_source=chosen[1] if chosen else "--zenoh-config",
        cfg=tuple(args.cfg or ()),
        multicast_scouting=bool(args.multicast_scouting),
        wait_for_recorder_s=float(getattr(args, "wait_for_recorder", 0.0) or 0.0),
    )


def transport_config_from_argv(argv: Sequence[str]) -> TransportConfig:
    """Parse transport flags alone (handy for tests and small tools)."""
    parser = argparse.ArgumentParser(add_help=False)
    add_transport_arguments(parser)
    return transport_config_from_args(parser.parse_args(list(argv)))
