"""The recorder node: everything on the bus into MCAP (``python -m stack.nodes.recorder``).

Subscribes to ``antfield/**`` (or the keys of ``--topics``; ``--regex`` and ``--exclude``
filter further) with raw subscriptions, so payloads reach the engine exactly as they came
off the bus. The Zenoh callback only copies the sample into the subscription's queue; one
writer thread drains it in batches (after a short linger, so a burst becomes one batch)
and hands each batch to the recording engine (:mod:`stack.recording.recorder`: selection,
the ``queue_size`` bound, validation, stamps, channels, metadata, splitting). The
subscriptions hold up to twice ``queue_size``; what they drop is counted as the bus
queue's. The recorder records one namespace, ``antfield/<ns>/**`` (``--namespace NS``,
else the running graph's, else ``default``: :mod:`stack.transport.namespaces`), so
graphs sharing a bus each keep their own file; ``--all-namespaces`` takes every one
(relative ``--topics`` names then match in any; its own token and node/status are in
``default``).
Samples it does not write to their key's channel (over the topic's size limit, another
encoding than the topic's, invalid) are counted and listed in the file's one diagnostics
channel, ``antfield/<namespace or default>/recorder/rejected``.

How each topic is written is the recording profile's (``--profile``,
:mod:`stack.recording.profiles`): by default the Foxglove-typed topics as foxglove-sdk
protobuf, antfield's own as the bytes that came off the bus; ``ros2``: ROS 2's types and
names in CDR, a file rosbag2 reads.

Presence: after its recording subscriptions, the recorder subscribes to
``antfield/<ns>/@recorder/*`` (nothing is published there, and no other subscription
matches it); a node of that namespace started with ``--wait-for-recorder S`` (the
launcher passes it when it runs a recorder) holds its first publication until that
subscription has reached its session, so its first messages (the map, its first
node/status) are recorded too. A recorder of another namespace does not end that wait,
and one of every namespace declares no presence (:mod:`stack.transport.presence`).

Readiness: once subscribed, the recorder declares its liveliness token
(``antfield/<ns>/@node/<name>``) and publishes its first node/status (counters
received/written/dropped/invalid/too_large/queued, ``written:<key>`` and, where not 0,
``invalid:<key>`` and ``too_large:<key>``, then every ``status_period_s``), publishes
probes on ``antfield/<ns>/_recorder_probe/<name>`` from a separate client session (to its
fixed listen endpoint, else to the hub or router it connects to) until one comes back
through its own subscription (probes are never recorded), and only then prints one line
to stdout::

    antfield-recorder ready pid=1234 path=runs/demo.mcap base=runs/demo.mcap keys=antfield/**
    probe=ok

(one line; ``base``: what split files are named after, ``runs/demo_001.mcap``, ...).

Every further file (a split) is announced on stdout as ``antfield-recorder file path=PATH``.
With ``metadata_stdin`` (the launcher sets it) each stdin line
``{"metadata": NAME, "data": {KEY: VALUE}}`` adds a metadata record to the open file and
every later one: how the launcher writes a restart's gap into the next file.

SIGINT or SIGTERM (or ``--for S``) closes the file (complete, indexed) and prints the
per-topic counts; exit 0. The recorder always stamps receive wall time and records keys
as they came, so it takes neither ``--use-sim-time`` nor ``--remap``.

A full disk (any failed write to the file) stops the recorder at once: the file is cut
back to its last whole record and closed with its summary, and one line on stderr,
``recorder: error: recording failed: PATH: cannot write: ... after N bytes; ...``; exit
:data:`EXIT_RECORDING_FAILED` (3: the launcher does not restart it onto the same disk).
Any other failure of the writer exits 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from pydantic import Field

from stack.errors import AntfieldError
from stack.messages import antfield as af
from stack.messages.topics import JSON_ENCODING, KEY_ROOT
from stack.nodes.base import Node, NodeParams, build_parser, parse_params, run_node, seconds
from stack.nodes.ready import RECORDER_FILE, RECORDER_READY
from stack.recording.profiles import PROFILES
from stack.recording.recorder import (
    DEFAULT_QUEUE,
    Recorder,
    RecorderReport,
    RecordingOptions,
    open_recording,
)
from stack.recording.writer import Compression, StorageFailed
from stack.transport.bus import BaseBus
from stack.transport.config import TransportConfig, parse_cfg, transport_config_from_args
from stack.transport.memory import key_matches
from stack.transport.namespaces import add_namespace_arguments, resolve_namespace
from stack.transport.presence import recorder_presence_expr
from stack.transport.samples import RawSample
from stack.transport.subscriptions import RawSubscription

log = logging.getLogger("stack.nodes.recorder")

READY_PREFIX = RECORDER_READY
PROBE_CHUNK = "_recorder_probe"
"""Keys ``antfield/<ns>/_recorder_probe/<name>`` carry readiness probes; never recorded."""
EXIT_RECORDING_FAILED = 3
"""The recorder's exit code when writing the recording failed (a full disk)."""


class RecorderParams(RecordingOptions, NodeParams):
    """The recorder's parameters: a superset of the launch file's ``record:`` section."""

    enabled: bool = True
    ready_timeout_s: float = Field(10.0, gt=0)
    """How long to wait for the readiness probe before announcing anyway (with a warning)."""
    status_period_s: float = Field(1.0, gt=0)
    """How often the recorder publishes its ``node/status`` (counters received/written/...)."""
    metadata_stdin: bool = False
    """Add the metadata records read from stdin, one JSON object a line
    (``{"metadata": NAME, "data": {...}}``): the launcher writes a restart's gap this way."""


def probe_key(namespace: str, name: str) -> str:
    """The key of a recorder's readiness probes."""
    return f"{KEY_ROOT}/{namespace}/{PROBE_CHUNK}/{name}"


def is_probe_key(key: str) -> bool:
    parts = key.split("/", 3)
    return len(parts) >= 3 and parts[0] == KEY_ROOT and parts[2] == PROBE_CHUNK


def confirm_ready(
    probe_key: str,
    seen: threading.Event,
    publish: Callable[[str, bytes, str], None],
    timeout: float,
) -> bool:
    """Publish probes on ``probe_key`` through ``publish`` until ``seen`` is set (one came
    back through the recorder's own subscriptions: True), or ``timeout`` s pass (False).

    ``publish`` should be a separate session joined like any other node (see
    :func:`probe_transport`): then a probe that arrives has crossed the recorder's real
    link, not only its session's local routing, and the subscription is known to the peers
    and routers a node starting now will ask."""
    deadline = time.monotonic() + timeout
    n = 0
    while time.monotonic() < deadline:
        n += 1
        with contextlib.suppress(AntfieldError):
            publish(probe_key, b'{"probe":%d}' % n, JSON_ENCODING)
        if seen.wait(min(0.05 * n, 0.25)):
            return True
    return False


def probe_transport(tc: TransportConfig) -> TransportConfig | None:
    """A client session that reaches the recorder the way a node started next would: to the
    recorder's fixed listen endpoints, else through the endpoints it connects to (the
    launcher's hub, a router). None when there is no such endpoint (only an ephemeral
    listener, or a Zenoh config file): probe through the recorder's own session."""
    if tc.zenoh_config is not None:
        return None
    connect, listen = tc.endpoints()
    for item in tc.cfg:  # --cfg connect/endpoints:[...] overrides the flags
        key, value = parse_cfg(item)
        with contextlib.suppress(json.JSONDecodeError):
            endpoints = json.loads(value)
            if key == "connect/endpoints" and isinstance(endpoints, list):
                connect = tuple(str(e) for e in endpoints)
            elif key == "listen/endpoints" and isinstance(endpoints, list):
                listen = tuple(str(e) for e in endpoints)
    fixed = tuple(e for e in listen if not e.endswith(":0"))
    targets = fixed or connect
    if not targets:
        return None
    return TransportConfig(mode="client", connect=targets[:1], listen=())


# --- the command line ------------------------------------------------------------------------


def add_recorder_arguments(parser: argparse.ArgumentParser) -> None:
    """The recording flags (each one a parameter; they override ``--params-json``)."""
    parser.add_argument("-o", "--output", help="output file (default runs/{name}-{time}.mcap)")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC",
                        help="topic names (scan) or keys (antfield/ns/scan) to record")
    parser.add_argument("--regex", nargs="+", metavar="RE", help="record keys matching these")
    parser.add_argument("--exclude", nargs="+", metavar="RE", help="leave out keys matching these")
    parser.add_argument("--max-size", type=float, metavar="MB", help="split files at this size")
    parser.add_argument("--max-duration", type=float, metavar="S",
                        help="split files after this many seconds")
    parser.add_argument("--compression", choices=[c.value for c in Compression])
    parser.add_argument("--queue-size", type=int, help=f"queue length (default {DEFAULT_QUEUE})")
    parser.add_argument("--validate", choices=["auto", "all", "sample", "none"],
                        help="decode every payload (all); all while the writer keeps up and "
                        "sample when the bus outpaces it (auto, the default); the first of "
                        "every key and then one in 100 (sample); or none (stamps still read)")
    parser.add_argument("--no-validate", action="store_true", help="same as --validate none")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file")
    parser.add_argument("--profile", choices=list(PROFILES),
                        help="how topics are written: foxglove (the default: Foxglove-typed "
                        "topics as protobuf with foxglove-sdk's schemas, the rest as JSON), "
                        "json (every payload as it came off the bus) or ros2 (what rosbag2 "
                        "reads: ROS 2 types and names, cdr)")
    parser.add_argument("--status-period", type=float, metavar="S",
                        help="publish node/status with the counters this often (default 1 s)")
    parser.add_argument("--launch-file", help="attach this launch file")
    parser.add_argument("--scenario", help="attach this scenario file")
    parser.add_argument("--params-file", action="append", default=[],
                        help="attach this parameter file (repeatable)")


def params_from_args(args: argparse.Namespace, name: str = "recorder") -> RecorderParams:
    """RecorderParams from ``--params-json`` with the flags on top."""
    given = parse_params(RecorderParams, args.params_json, name)
    data: dict[str, Any] = given.model_dump(mode="json", by_alias=True, exclude_unset=True)
    flags: dict[str, Any] = {
        "path": args.output, "topics": args.topics, "regex": args.regex,
        "exclude": args.exclude, "max_size_mb": args.max_size,
        "max_duration_s": args.max_duration, "compression": args.compression,
        "queue_size": args.queue_size, "launch_file": args.launch_file,
        "scenario": args.scenario, "status_period_s": args.status_period,
        "profile": args.profile,
    }
    data.update({k: v for k, v in flags.items() if v is not None})
    if args.validate:
        data["validate"] = args.validate
    if args.no_validate:
        data["validate"] = "none"
    if args.overwrite:
        data["overwrite"] = True
    if args.params_file:
        data["params_files"] = [*given.params_files, *args.params_file]
    return parse_params(RecorderParams, json.dumps(data), name)


# --- the node --------------------------------------------------------------------------------


class RecorderNode(Node[RecorderParams]):
    """Raw subscriptions -> writer thread -> the recording engine; its counters in
    node/status, the ready line once a probe came back (see the module doc)."""

    TYPE = "recorder"
    PARAMS = RecorderParams
    PUBLISHES = ()
    SUBSCRIBES = ()  # key expressions, not registry topics: its node/status lists them
    topic_flags = False
    every_namespace = True  # --namespace None: resolved in run(), or --all-namespaces
    namespace_help = ("default: the running graph's, else default; every namespace only "
                      "with --all-namespaces")
    linger_s = 0.002
    """How long the writer waits after the first sample of a batch, so a burst is one."""

    def __init__(
        self,
        bus: BaseBus,
        params: RecorderParams,
        *,
        name: str | None = None,
        use_sim_time: bool = False,
        namespace: str | None = None,
        argv: Sequence[str] | None = None,
    ) -> None:
        super().__init__(bus, params, name=name, use_sim_time=use_sim_time)
        self.status_period_s = params.status_period_s
        self.namespace = namespace
        """Where relative ``topics`` resolve; None: every namespace."""
        self.argv = list(sys.argv[1:] if argv is None else argv)
        self.transport: TransportConfig | None = None
        """The session's transport (from the command line): the probe session joins it."""
        self.for_s: float | None = None
        self.report_json = False
        self.engine: Recorder | None = None
        self.report: RecorderReport | None = None
        self.fatal: str | None = None
        self.probe_ok = False
        self.probe_key = probe_key(bus.namespace, self.name)
        self._probed = threading.Event()
        self._subs: list[RawSubscription] = []
        self._presence: RawSubscription | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._error: BaseException | None = None
        self.storage_failed = False
        """The recording failed for its storage (a full disk): exit 3, not 2."""
        self._files = 0

    # --- the command line -------------------------------------------------------------------
    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--for", dest="for_s", type=seconds, metavar="S",
                            help="stop after this many seconds")
        parser.add_argument("--json", action="store_true",
                            help="print the final report as one JSON line")
        add_recorder_arguments(parser)
        add_namespace_arguments(parser, spans=True, namespace=False)

    @classmethod
    def params_from_args(cls, args: argparse.Namespace) -> RecorderParams:
        return params_from_args(args, args.name)

    def configure(self, args: argparse.Namespace) -> None:
        self.namespace = args.namespace
        self.for_s = args.for_s
        self.report_json = bool(args.json)
        self.transport = transport_config_from_args(args)

    # --- the node ---------------------------------------------------------------------------
    @property
    def rate_hz(self) -> float:
        return 1.0  # the loop only publishes node/status; the writer thread records

    def setup(self) -> None:
        if not self.params.enabled:
            self.request_stop()
            return
        try:
            self.engine = engine = open_recording(self.params, name=self.name,
                                                  namespace=self.namespace, argv=self.argv,
                                                  ignore=is_probe_key, on_file=self._on_file)
        except StorageFailed as err:
            self.storage_failed, self.fatal = True, f"recording failed: {err}"
            self.request_stop()
            return
        exprs = engine.key_exprs
        if not any(key_matches(e, self.probe_key) for e in exprs):
            exprs = [*exprs, self.probe_key]
        for expr in exprs:
            self._subs.append(self.bus.subscribe_raw(expr, queue_size=2 * engine.queue_size))
        # Declared last: a link that exists already carries it after the recording ones,
        # and a new link is sent all of the session's subscriptions in one burst.
        if self.namespace is not None:
            self._presence = self.bus.subscribe_raw(recorder_presence_expr(self.namespace),
                                                    queue_size=1)
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()
        if self.params.metadata_stdin:
            threading.Thread(target=self._read_metadata, args=(sys.stdin,),
                             name="recorder-metadata", daemon=True).start()

    def _on_file(self, path: object) -> None:
        """Every file after the first (whose path is in the ready line): one stdout line."""
        self._files += 1
        if self._files > 1:
            print(f"{RECORDER_FILE} path={path}", flush=True)

    def _read_metadata(self, stream: Any) -> None:
        """Metadata records from ``stream`` (stdin), one JSON object a line, until EOF."""
        for line in stream:
            if not line.strip():
                continue
            try:
                item = json.loads(line)
                name = str(item["metadata"])
                data = {str(k): str(v) for k, v in dict(item["data"]).items()}
            except (ValueError, KeyError, TypeError):
                log.warning("stdin: not a metadata line: %.80s", line.strip())
                continue
            try:
                assert self.engine is not None
                self.engine.add_metadata(name, data)
            except AntfieldError as err:
                log.warning("metadata %s not written: %s", name, err)
                return

    def announce(self) -> None:
        """Token and first node/status, then the readiness probes (the ready line is
        :meth:`ready_line`, printed by :func:`run` once this returns)."""
        super().announce()
        if self.engine is None:
            return
        with contextlib.ExitStack() as probes:
            publish = self.bus.publish_raw
            probe_tc = self._probe_transport()
            if probe_tc is not None:
                from stack.transport.zenoh_bus import ZenohBus

                try:
                    publish = probes.enter_context(
                        ZenohBus(probe_tc, self.bus.namespace)
                    ).publish_raw
                except AntfieldError as err:
                    log.warning("probe session: %s; probing through the recorder's own", err)
            timeout = self.params.ready_timeout_s
            self.probe_ok = confirm_ready(self.probe_key, self._probed, publish, timeout)
        if not self.probe_ok:
            log.warning("no readiness probe came back in %.1f s; announcing anyway", timeout)
        self.stop_after(self.for_s)

    def _probe_transport(self) -> TransportConfig | None:
        """A separate session only for a Zenoh bus opened from the command line."""
        if self.transport is None:
            return None
        from stack.transport.zenoh_bus import ZenohBus

        return probe_transport(self.transport) if isinstance(self.bus, ZenohBus) else None

    def ready_line(self) -> str:
        """What the launcher waits for on stdout (:data:`READY_PREFIX`)."""
        assert self.engine is not None
        paths = ",".join(str(p) for p in self.engine.paths)
        return (f"{READY_PREFIX} pid={os.getpid()} path={paths} "
                f"base={self.engine.writer.base} keys={','.join(self.engine.key_exprs)} "
                f"probe={'ok' if self.probe_ok else 'timeout'}")

    def tick(self, now_ns: int) -> None:
        del now_ns  # nothing to do on the node's loop

    def status(self) -> af.NodeStatus:
        status = super().status()
        if self.engine is None:
            return status
        counters = {**status.counters, **self.recording_counters()}
        return status.model_copy(update={
            "counters": counters,
            "subscribes": tuple(self.engine.key_exprs),
            "message": self.message or ", ".join(str(p) for p in self.engine.paths),
        })

    def recording_counters(self) -> dict[str, int]:
        """The engine's counters (received, written, dropped, invalid, too_large,
        ``written:<key>``, ``invalid:<key>``, ``too_large:<key>``) with the bus queues'
        drops in ``dropped``, what waits in them as ``queued``, and
        ``missed:<key>`` for samples lost on the way (``bus.missed()``)."""
        assert self.engine is not None
        out = self.engine.counters()
        out["dropped"] += self._bus_dropped()
        out["queued"] = sum(sub.pending for sub in self._subs)
        out.update({f"missed:{k}": n for k, n in self.bus.missed().items()})
        return out

    def _bus_dropped(self) -> int:
        return sum(self.bus.stats[sub.stats_name].dropped for sub in self._subs)

    # --- the writer thread ------------------------------------------------------------------
    def _drain(self) -> list[RawSample]:
        if len(self._subs) == 1:
            return self._subs[0].drain()
        out: list[RawSample] = []
        for sub in self._subs:
            out.extend(sub.drain())
        return out

    def _wait(self, timeout: float) -> bool:
        if len(self._subs) == 1:
            return self._subs[0].wait(timeout)
        if any(sub.pending for sub in self._subs):
            return True
        return self._subs[0].wait(min(timeout, 0.02)) or any(s.pending for s in self._subs)

    def _record(self, batch: list[RawSample]) -> None:
        if not self._probed.is_set() and any(raw.key == self.probe_key for raw in batch):
            self._probed.set()
        assert self.engine is not None
        self.engine.record_batch(batch)  # RawSample is a stack.recording Received

    def _run(self) -> None:
        try:
            while not self._stopping.is_set():
                if not self._wait(0.1):
                    continue
                if self.linger_s > 0:
                    self._stopping.wait(self.linger_s)
                self._record(self._drain())
            self._record(self._drain())
        except AntfieldError as err:  # a full disk: one line at the stop, now
            self._error = err
            self.set_state("error", str(err))
            self.request_stop()
        except BaseException as err:  # reported at the stop; the process exits 2
            self._error = err
            log.exception("recorder writer failed")
            self.request_stop()

    def on_stop(self) -> None:
        """Write what is waiting, unsubscribe, finish the file (:attr:`report`); a writer
        failure is kept in :attr:`fatal`."""
        if self.engine is None:
            return
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(30.0)
        bus_dropped = self._bus_dropped()
        if self._presence is not None:
            self._presence.close()
        for sub in self._subs:
            sub.close()
        try:
            self.report = self.engine.finish(bus_dropped)
        except StorageFailed as err:
            self.storage_failed, self.fatal = True, f"recording failed: {err}"
        except AntfieldError as err:
            self.fatal = str(err)
        self.report = self.engine.report
        if isinstance(self._error, StorageFailed):
            self.storage_failed, self.fatal = True, f"recording failed: {self._error}"
        elif self._error is not None:
            self.fatal = f"recorder writer failed: {self._error}"


# --- the process -----------------------------------------------------------------------------


def run(
    args: argparse.Namespace | None = None,
    *,
    argv: Sequence[str] | None = None,
    bus: BaseBus | None = None,
) -> int:
    """Run the recorder from ``argv`` (or from ``args`` parsed by ``antfield record``):
    the ready line, then the report at the end; 2 on bad input or a failed writer, 3
    (:data:`EXIT_RECORDING_FAILED`) when the recording failed (a full disk)."""
    nodes: list[RecorderNode] = []
    if args is None:
        args = build_parser(RecorderNode).parse_args(argv)
    try:  # before the bus opens: its token and node/status go into the recorded namespace
        args.namespace = resolve_namespace(args.namespace, args.all_namespaces)
    except AntfieldError as err:
        print(f"recorder: error: {err}", file=sys.stderr, flush=True)
        return 2

    def ready(node: Node[Any]) -> None:
        assert isinstance(node, RecorderNode)
        nodes.append(node)
        if node.fatal is not None:
            return  # the file could not even start: the error line follows
        if node.engine is None:
            print("recorder disabled (enabled: false)", flush=True)
        else:
            print(node.ready_line(), flush=True)

    code = run_node(RecorderNode, argv, bus=bus, on_ready=ready, args=args)
    if code != 0 or not nodes:
        return code
    node = nodes[0]
    if node.fatal is not None:
        print(f"recorder: error: {node.fatal}", file=sys.stderr, flush=True)
        return EXIT_RECORDING_FAILED if node.storage_failed else 2
    if node.report is not None:
        if node.report_json:
            print(json.dumps(node.report.as_dict(), separators=(",", ":")), flush=True)
        else:
            for line in node.report.lines():
                print(line, flush=True)
    return 0


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    return run(argv=argv, bus=bus)


if __name__ == "__main__":
    sys.exit(main())

