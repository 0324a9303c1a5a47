"""The node base: common flags, parameters, bus, liveliness, status and the fixed-rate loop.

Every node process is ``python -m MODULE --name NAME --namespace NS --params-json '{..}'
[--use-sim-time] [--remap from:=to]...`` plus the transport flags of
:mod:`stack.transport.config`. :func:`main` parses them, validates the parameters
against the node's pydantic model (an error names the node and the field, exit 2),
opens a :class:`~stack.transport.zenoh_bus.ZenohBus` (or takes an injected bus, e.g.
:class:`~stack.transport.memory.InMemoryBus` in tests), and runs the node until
SIGINT or SIGTERM, after which it stops cleanly and exits 0.

A :class:`Node` owns I/O and rate, never an algorithm. It declares its liveliness
token, publishes ``node/status`` every ``status_period_s`` of wall time and on every
state change (with the bus's drop and decode counters and its own), and calls
:meth:`Node.tick` at ``rate_hz`` of node time: wall time, or with ``use_sim_time`` the
clock topic (:mod:`stack.nodes.clock`), so a paused clock pauses the loop.

When to tick is the node's scheduler's decision (:meth:`Node.make_scheduler`, see
:mod:`stack.nodes.scheduling`): by default a fixed grid of slots one period apart in
node time, where a :meth:`Node.trigger` from a subscription callback (the planner's on
a new map or goal) ticks at once; the controller's scheduler instead locks its grid
onto the scans.

Subscriptions store the newest sample in callback mode (on the bus's dispatcher
thread), or with ``direct_inputs`` on the node thread itself (the transport only
queues and wakes the loop, one thread hand-off fewer); ticks read them on the node
thread. Malformed payloads are counted and dropped by the bus.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from stack.errors import AntfieldError, ConfigError
from stack.messages import Message
from stack.messages import antfield as af
from stack.messages.topics import CLOCK, NODE_PARAMS, NODE_STATUS, Topic, parse_remaps
from stack.nodes.clock import NodeClock, SimClockFollower, WallClock
from stack.nodes.scheduling import FixedRate, Scheduler
from stack.transport.bus import BaseBus
from stack.transport.config import add_transport_arguments, transport_config_from_args
from stack.transport.samples import Sample

log = logging.getLogger("stack.nodes")

M = TypeVar("M", bound=Message)
P = TypeVar("P", bound="NodeParams")


class NodeParams(BaseModel):
    """Base of every node's parameters: frozen, unknown keys refused."""

    model_config = ConfigDict(frozen=True, extra="forbid")


class Latest(Generic[M]):
    """The newest sample of a subscription and the node time it arrived at."""

    def __init__(self) -> None:
        self.sample: Sample[M] | None = None
        self.received_ns = 0
        self.count = 0

    @property
    def msg(self) -> M | None:
        s = self.sample
        return None if s is None else s.msg


class Node(ABC, Generic[P]):
    """One node: subclass, declare ``TYPE`` (the launch registry's name), ``PARAMS``,
    ``PUBLISHES`` and ``SUBSCRIBES`` (topic registry names, before remapping), implement
    :meth:`setup` (subscriptions) and :meth:`tick` (one period's work)."""

    TYPE: ClassVar[str]
    PARAMS: ClassVar[type[NodeParams]]
    PUBLISHES: ClassVar[tuple[str, ...]] = ()
    SUBSCRIBES: ClassVar[tuple[str, ...]] = ()
    status_period_s: float = 1.0
    direct_inputs: ClassVar[bool] = False
    """Run subscription handlers (``keep_latest``, the clock) on the node thread; for a
    node whose ticks are short, so its inputs are never held up for long."""
    status_slack_s: ClassVar[float] = 0.01
    """Periodic node/status waits for this much wall time before the next tick (so
    building it never delays a tick), or for two status periods at most."""
    topic_flags: ClassVar[bool] = True
    """Whether the command line has ``--use-sim-time`` and ``--remap`` (the recorder, which
    records keys as they came and stamps receive wall time, has neither)."""
    every_namespace: ClassVar[bool] = False
    """Without ``--namespace`` the node spans every namespace (the Foxglove bridge; the
    recorder's ``run`` picks one first, by :mod:`stack.transport.namespaces`):
    ``args.namespace`` is then None, and its bus (token, node/status) is in ``default``."""
    namespace_help: ClassVar[str] = ""
    """What ``--namespace`` defaults to, for its help, when not the node's usual default."""

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        """Add the node type's own flags to the common ones (none by default)."""

    @classmethod
    def params_from_args(cls, args: argparse.Namespace) -> NodeParams:
        """The parameters from the parsed command line: ``--params-json`` (a node with
        flags of its own folds them in here)."""
        return parse_params(cls.PARAMS, args.params_json, args.name)

    def configure(self, args: argparse.Namespace) -> None:
        """Read the node type's own flags that are not parameters; :func:`run_node`
        calls it after construction, before :meth:`connect`."""

    def __init__(
        self,
        bus: BaseBus,
        params: P,
        *,
        name: str | None = None,
        use_sim_time: bool = False,
        clock: NodeClock | None = None,
    ) -> None:
        self.bus = bus
        self.params = params
        self.name = name or self.TYPE
        self.use_sim_time = use_sim_time
        self.sim_clock: SimClockFollower | None = None
        if clock is None:
            if use_sim_time:
                self.sim_clock = SimClockFollower()
                clock = self.sim_clock
            else:
                clock = WallClock()
        self.clock: NodeClock = clock
        self.state: af.NodeState = "starting"
        self.message = ""
        self.counters: dict[str, int] = {}
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._triggered = False
        self._token: Any = None
        self._last_status = -float("inf")
        self._stop_timer: threading.Timer | None = None
        self._started = False

    # --- what a node implements -------------------------------------------------------------
    @property
    @abstractmethod
    def rate_hz(self) -> float:
        """Ticks per second of node time."""

    @abstractmethod
    def setup(self) -> None:
        """Declare subscriptions and publish what is known at start."""

    @abstractmethod
    def tick(self, now_ns: int) -> None:
        """One period's work at node time ``now_ns``."""

    def on_stop(self) -> None:
        """Called once on the node thread before the bus closes."""

    def warm_up(self) -> None:
        """Pay one-off costs (JIT caches, first calls) before the node announces itself,
        so they overlap with the rest of the graph starting rather than delaying the
        first tick; :func:`main` calls it between :meth:`connect` and :meth:`announce`.
        Must not consume seeded randomness or publish."""

    def make_scheduler(self, period_ns: int) -> Scheduler:
        """The scheduler deciding when :meth:`spin` ticks, one period ``period_ns`` of
        node time: :class:`~stack.nodes.scheduling.FixedRate` (a trigger ticks at once)
        unless the node needs another; its counters go to the node's."""
        return FixedRate(period_ns, self.counters)

    # --- helpers for subclasses -------------------------------------------------------------
    def now_ns(self) -> int:
        return self.clock.now_ns()

    def keep_latest(
        self, topic: Topic[M], *, on_sample: Callable[[Sample[M]], None] | None = None
    ) -> Latest[M]:
        """Subscribe to ``topic`` keeping only its newest sample (callback mode)."""
        holder: Latest[M] = Latest()

        def store(sample: Sample[M]) -> None:
            holder.sample = sample
            holder.received_ns = self.clock.now_ns()
            holder.count += 1
            if on_sample is not None:
                on_sample(sample)

        self.bus.subscribe(topic, store, wake=self._wake if self.direct_inputs else None)
        return holder

    def publish(self, topic: Topic[Any], msg: Message) -> None:
        self.bus.publish(topic, msg)

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n

    def trigger(self) -> None:
        """Tick as soon as possible (safe from any thread)."""
        self._triggered = True
        self._wake.set()

    def set_state(self, state: af.NodeState, message: str = "") -> None:
        """Change the reported state; a change is published at once."""
        if (state, message) != (self.state, self.message):
            self.state, self.message = state, message
            if self._started and not self.bus.closed:
                self.publish_status()

    def status(self) -> af.NodeStatus:
        counters = dict(self.counters)
        for topic, stats in self.bus.stats.snapshot().items():
            for key, value in stats.items():
                counters[f"{topic}.{key}"] = value
        return af.NodeStatus(
            stamp_ns=max(self.clock.now_ns(), 0),
            node=self.name,
            state=self.state,
            message=self.message,
            pid=os.getpid(),
            publishes=self.PUBLISHES,
            subscribes=self.SUBSCRIBES,
            counters=counters,
        )

    def publish_status(self) -> None:
        self._last_status = time.monotonic()
        self.publish(NODE_STATUS, self.status())

    # --- lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        """:meth:`connect`, then :meth:`announce`."""
        self.connect()
        self.announce()

    def connect(self) -> None:
        """Declare the publishers, subscribe to the clock, run :meth:`setup`. Publishers
        are declared first: a Zenoh 1.x publisher declared just as its subscribers appear
        can lose its first samples (see ``Bus.advertise``). :func:`main` connects before
        :meth:`warm_up`, so routes form and latched answers arrive while it runs."""
        self.bus.advertise(NODE_STATUS, NODE_PARAMS, *self.PUBLISHES)
        if self.sim_clock is not None:
            follower = self.sim_clock

            def on_clock(sample: Sample[af.Clock]) -> None:
                was_running = follower.running
                follower.update(sample.msg)
                if follower.running != was_running:
                    self._wake.set()

            self.bus.subscribe(CLOCK, on_clock, wake=self._wake if self.direct_inputs else None)
        self.setup()

    def announce(self) -> None:
        """Declare the liveliness token, publish the resolved parameters (``node/params``,
        latched: a recording holds them as data) and the first status: the node is up."""
        self._token = self.bus.declare_node(self.name)
        self._started = True
        self.set_state("running" if self.state == "starting" else self.state, self.message)
        self.publish_status()
        self.publish(NODE_PARAMS, af.NodeParameters(
            stamp_ns=max(self.clock.now_ns(), 0), node=self.name, node_type=self.TYPE,
            params=self.params.model_dump(mode="json"),
        ))

    def stop_after(self, seconds: float | None) -> None:
        """Stop after ``seconds`` of wall time, whatever the node clock does (``--for``)."""
        if seconds is None:
            return
        timer = threading.Timer(seconds, self.request_stop)
        timer.daemon = True
        timer.start()
        self._stop_timer = timer

    def request_stop(self) -> None:
        """Ask the loop to end (safe from signal handlers and other threads)."""
        self._stop.set()
        self._wake.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def spin(self, *, max_wall_s: float | None = None) -> None:
        """The loop until :meth:`request_stop` (or ``max_wall_s``): ticks when the
        scheduler of :meth:`make_scheduler` says, node/status in the slack between."""
        sched = self.make_scheduler(round(1e9 / self.rate_hz))
        fresh = True  # the next pass starts a grid: the first one, or after a pause
        end = None if max_wall_s is None else time.monotonic() + max_wall_s
        while not self._stop.is_set():
            self.bus.run_pending()
            if end is not None and time.monotonic() >= end:
                break
            status_due = time.monotonic() - self._last_status >= self.status_period_s
            if not self.clock.running:
                if status_due:
                    self.publish_status()
                fresh = True
                self._wake.wait(0.05)
                self._wake.clear()
                continue
            now = self.clock.now_ns()
            if fresh or now < sched.last_ns:
                fresh, self._triggered = False, False
                sched.reset(now)
                self._run_tick(now)
                continue
            if self._triggered:
                self._triggered = False
                if sched.on_trigger(now):
                    self._run_tick(now)
                    sched.after_tick(now, triggered=True)
                    continue
            due = sched.next_due()
            if now >= due:
                self._run_tick(now)
                sched.after_tick(now, triggered=False)
                continue
            wait = min(self.clock.wall_s_until(due), self.status_period_s, 0.1)
            if status_due and (wait >= self.status_slack_s or time.monotonic() - self._last_status
                               >= 2 * self.status_period_s):
                self.publish_status()  # in the slack between ticks, not just before one
                continue
            if self._wake.wait(wait):
                self._wake.clear()

    def _run_tick(self, now_ns: int) -> None:
        try:
            self.tick(now_ns)
            self.count("ticks")
        except AntfieldError as err:
            self.count("tick_errors")
            self.set_state("degraded", f"{type(err).__name__}: {err}")
            log.warning("%s: %s", self.name, err)
        except Exception as err:  # a node keeps running whatever one tick does
            self.count("tick_errors")
            self.set_state("degraded", f"{type(err).__name__}: {err}")
            log.exception("%s: tick failed", self.name)

    def close(self) -> None:
        """Stop: :meth:`on_stop`, a final ``stopped`` status, undeclare, close the bus."""
        if self.bus.closed:
            return
        if self._stop_timer is not None:
            self._stop_timer.cancel()
        try:
            self.on_stop()
            self.state, self.message = "stopped", ""
            self.publish_status()
        finally:
            if self._token is not None:
                self._token.close()
            self.bus.close()

    def run(self) -> None:
        """start, spin until stopped, close."""
        try:
            self.start()
            self.spin()
        finally:
            self.close()


# --- the command line -------------------------------------------------------------------------


def seconds(text: str) -> float:
    """An argparse type: a duration in seconds, finite and > 0 (``--for S``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 s, got {text}")
    return value


def params_help(model: type[BaseModel]) -> str:
    """One line per parameter: name, type, default, description."""
    lines = []
    for fname, f in model.model_fields.items():
        ann = getattr(f.annotation, "__name__", None) or str(f.annotation).replace("typing.", "")
        default = (
            "required"
            if f.is_required()
            else f"default {f.get_default(call_default_factory=True)!r}"
        )
        text = f"  {fname} ({ann}, {default})"
        if f.description:
            text += f": {f.description}"
        lines.append(text)
    return "\n".join(lines)


def build_parser(node_cls: type[Node[Any]], prog: str | None = None) -> argparse.ArgumentParser:
    module = sys.modules.get(node_cls.__module__)
    spec = getattr(module, "__spec__", None)
    module_name = spec.name if spec is not None else node_cls.__module__
    doc = ((module.__doc__ if module else None) or node_cls.__doc__ or node_cls.TYPE).strip()
    epilog = (
        f"publishes: {', '.join(node_cls.PUBLISHES)}\n"
        f"subscribes: {', '.join(node_cls.SUBSCRIBES)}\n\n"
        f"parameters (--params-json keys):\n{params_help(node_cls.PARAMS)}"
    )
    parser = argparse.ArgumentParser(
        prog=prog or f"python -m {module_name}",
        description=doc,
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    name = node_cls.TYPE
    parser.add_argument("--name", default=name, help=f"node name (default {name})")
    parser.add_argument(
        "--namespace",
        default=None if node_cls.every_namespace else "default",
        help="key layout antfield/<namespace>/<topic>"
        + (f" ({node_cls.namespace_help})" if node_cls.namespace_help else
           " (default: every namespace)" if node_cls.every_namespace else ""),
    )
    parser.add_argument(
        "--params-json", default="{}", metavar="JSON", help="parameters as one JSON object"
    )
    if node_cls.topic_flags:
        parser.add_argument(
            "--use-sim-time", action="store_true", help="run on the clock topic, not wall time"
        )
        parser.add_argument(
            "--remap",
            action="append",
            default=[],
            metavar="FROM:=TO",
            help="publish/subscribe topic FROM under the name TO (repeatable)",
        )
    parser.add_argument("--log-level", default="INFO", help="Python logging level")
    node_cls.add_arguments(parser)
    add_transport_arguments(parser)
    return parser


def parse_params(model: type[P], text: str, node: str) -> P:
    """Validate ``--params-json`` text; ConfigError names the node and the field."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"node {node}: --params-json is not valid JSON: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"node {node}: --params-json must be a JSON object")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "(root)"
        msg = "unknown parameter" if first["type"] == "extra_forbidden" else first["msg"]
        more = f" (and {err.error_count() - 1} more)" if err.error_count() > 1 else ""
        raise ConfigError(
            f"node {node}: parameter {where}: {msg}{more} "
            f"(known: {', '.join(model.model_fields)})"
        ) from None


def run_node(
    node_cls: type[Node[Any]],
    argv: Sequence[str] | None = None,
    *,
    bus: BaseBus | None = None,
    on_ready: Callable[[Node[Any]], None] | None = None,
    args: argparse.Namespace | None = None,
) -> int:
    """Run a node from the command line (or from ``args`` already parsed by a parser
    with the flags of :func:`build_parser`, e.g. a subcommand's); 0 after a clean stop,
    2 on a configuration error."""
    parser = build_parser(node_cls)
    if args is None:
        args = parser.parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.INFO),
        format=f"%(levelname)s {args.name}: %(message)s",
    )
    try:
        params = node_cls.params_from_args(args)
        remaps = parse_remaps(getattr(args, "remap", []))
        if bus is None:
            from stack.transport.zenoh_bus import ZenohBus

            namespace = args.namespace or "default"
            bus = ZenohBus(transport_config_from_args(args), namespace, remaps=remaps)
        node = node_cls(bus, params, name=args.name,
                        use_sim_time=getattr(args, "use_sim_time", False))
        node.configure(args)
    except AntfieldError as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        if bus is not None:
            bus.close()
        return 2

    def on_signal(signum: int, frame: object) -> None:
        node.request_stop()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
    try:
        node.connect()
        node.warm_up()
        node.announce()
        if on_ready is not None:
            on_ready(node)
        # Everything alive now lives as long as the process: keep it out of the
        # collector's generations, so no tick pays for a full collection of start-up
        # objects (pydantic schemas, numpy, zenoh, the scenario).
        gc.collect()
        gc.freeze()
        node.spin()
    except AntfieldError as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        node.close()
        return 2
    finally:
        node.close()
    return 0
