"""``antfield replay FILE [FILE ...]``: put recordings back on the bus, or re-drive them offline.

On the bus: original timing scaled by ``--rate`` (0 = as fast as possible), ``--loop``,
``--start-offset``, ``--duration``, topic filters, ``--remap old:=new``, ``--clock`` (the
recording's time as the simulation clock), ``--paused`` (space pauses/resumes, the right
arrow steps one message, when stdin is a terminal). Ends with the timing error it measured.

In one namespace: ``--namespace NS`` replays NS's keys alone (and its ``--clock``); without
it, the recording's namespace when it holds one, and ``--all-namespaces`` replays every one
(:mod:`stack.transport.namespaces`).

Offline: ``--through planner,controller [--json]`` feeds the recorded inputs into fresh
planner and controller objects and compares their output with the recorded one; exit 1 when
they diverge.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

from stack.errors import ConfigError
from stack.messages.topics import DEFAULT_NAMESPACE, KEY_ROOT, TOPICS, parse_remaps
from stack.nodes.redrive import RedriveConfig, parse_stages, redrive
from stack.recording.replay import (
    Player,
    ReplayOptions,
    TopicSelector,
    clock_payload,
    plan_replay,
    recording_span,
    replayed_keys,
)
from stack.transport.config import add_transport_arguments, transport_config_from_args
from stack.transport.namespaces import add_namespace_arguments, resolve_namespace
from tools.argtypes import non_negative_float, positive_float, positive_int


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "replay",
        help="publish recordings on the bus at their timing, or re-drive planner/controller",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("files", nargs="+", help="MCAP files (merged by log time)")
    p.add_argument("--rate", type=non_negative_float, default=1.0,
                   help="speed factor (0: as fast as possible)")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--loops", type=positive_int, help="with --loop: stop after this many passes")
    p.add_argument("--start-offset", type=non_negative_float, default=0.0, metavar="S",
                   help="skip the first S seconds (latched topics are published first)")
    p.add_argument("--duration", type=positive_float, metavar="S", help="play only S seconds")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="names or keys to replay")
    p.add_argument("--regex", nargs="+", metavar="RE", help="keys matching these")
    p.add_argument("--exclude", nargs="+", metavar="RE", help="leave out keys matching these")
    p.add_argument("--remap", action="append", default=[], metavar="OLD:=NEW",
                   help="publish OLD (name or key) on NEW (repeatable)")
    p.add_argument("--clock", action="store_true",
                   help="publish the recording's time on clock (recorded clock left out)")
    p.add_argument("--clock-hz", type=positive_float, default=100.0, help="clock ticks per second")
    add_namespace_arguments(p, spans=True)
    p.add_argument("--paused", action="store_true", help="start paused (space, right arrow)")
    p.add_argument("--wait-subscribers", type=non_negative_float, default=2.0, metavar="S",
                   help="wait up to S s for a subscriber of a replayed topic in --namespace "
                        "before publishing, so the first messages are not lost (default 2; "
                        "0: publish at once)")
    p.add_argument("--realtime", action="store_true",
                   help="publish from a SCHED_FIFO thread if permitted (timing under CPU load)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON line")
    g = p.add_argument_group("offline re-drive")
    g.add_argument("--through", metavar="STAGES",
                   help="planner,controller: re-drive these offline instead of publishing")
    g.add_argument("--controller", metavar="NAME",
                   help="default: the controller and parameters the recording's controller "
                        "node published on node/params, iapf when it reported none; a "
                        "different name replaces the recorded controller and drops its "
                        "parameters")
    g.add_argument("--controller-params", default="{}", metavar="JSON",
                   help="controller parameters applied on top of the recorded (or default) ones")
    g.add_argument("--planner-params", default="{}", metavar="JSON",
                   help="parameters of the planner each recorded path names")
    g.add_argument("--range-max", type=float, default=float("inf"), metavar="M",
                   help="LiDAR range limit, used only when the recording has no controller "
                        "parameters (recorded ones carry it)")
    g.add_argument("--inflate", type=non_negative_float, default=0.0, metavar="M",
                   help="map inflation the planner node used")
    g.add_argument("--tolerance", type=non_negative_float, default=0.0,
                   help="largest difference still identical (default 0: bit-identical)")
    g.add_argument("--redrive-namespace", metavar="NS",
                   help="namespace of the navigation topics (default: --namespace, else the "
                   "only one)")
    add_transport_arguments(p)
    p.set_defaults(func=run)


def _json_object(text: str, flag: str) -> dict[str, Any]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"{flag}: not JSON: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"{flag}: expected a JSON object")
    return data


def run(args: argparse.Namespace) -> int:
    if args.through:
        return _redrive(args)
    return _replay(args)


def _redrive(args: argparse.Namespace) -> int:
    config = RedriveConfig(
        controller=args.controller,
        controller_params=_json_object(args.controller_params, "--controller-params"),
        planner_params=_json_object(args.planner_params, "--planner-params"),
        range_max_m=args.range_max,
        inflate_m=args.inflate,
        atol=args.tolerance,
        namespace=args.redrive_namespace or args.namespace,
    )
    report = redrive(args.files, parse_stages(args.through), config)
    if args.json:
        print(json.dumps(report.as_dict(), separators=(",", ":"), default=str))
    else:
        print("\n".join(report.lines()))
    return 0 if report.identical else 1


@contextlib.contextmanager
def _keys(player: Player) -> Iterator[None]:
    """Space toggles pause, right arrow steps, when stdin is a terminal."""
    if not sys.stdin.isatty():
        yield
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    old = termios.tcgetattr(fd)
    done = threading.Event()

    def loop() -> None:
        while not done.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            data = os.read(fd, 8)
            if b" " in data:
                player.toggle()
                print("[paused]" if player.paused else "[playing]", file=sys.stderr)
            elif b"\x1b[C" in data:
                player.step()

    tty.setcbreak(fd)
    thread = threading.Thread(target=loop, name="replay-keys", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join(1.0)
        termios.tcsetattr(fd, termios.TCSADRAIN, old)


def recorded_namespaces(files: list[str], selector: TopicSelector) -> set[str]:
    """The namespaces of the recordings' keys (``antfield/<ns>/...``) that ``selector``
    takes (``--regex antfield/robot/.*`` names its namespace)."""
    out = set()
    for key in recording_span(files).topics:
        parts = key.split("/", 2)
        if len(parts) == 3 and parts[0] == KEY_ROOT and selector.matches(key):
            out.add(parts[1])
    return out


def _replay(args: argparse.Namespace) -> int:
    from stack.transport.zenoh_bus import ZenohBus

    found = None
    if args.namespace is None and not args.all_namespaces:
        found = recorded_namespaces(args.files, TopicSelector.of(args.topics, args.regex,
                                                                 args.exclude))
    namespace = resolve_namespace(args.namespace, args.all_namespaces, found,
                                  f"in {', '.join(args.files)}")
    bus_namespace = namespace or DEFAULT_NAMESPACE
    options = ReplayOptions(
        rate=args.rate, loop=args.loop, max_loops=args.loops, start_offset_s=args.start_offset,
        duration_s=args.duration, remaps=parse_remaps(args.remap), clock=args.clock,
        clock_hz=args.clock_hz, clock_namespace=bus_namespace, paused=args.paused,
    )
    selector = TopicSelector.of(args.topics, args.regex, args.exclude, namespace)
    window, items = plan_replay(args.files, options, selector)
    keys = replayed_keys(args.files, options, selector)
    with ZenohBus(transport_config_from_args(args), bus_namespace) as bus:
        _wait_for_subscriber(bus, keys, args.wait_subscribers)

        def on_pause(paused: bool, sim_ns: int) -> None:
            if options.clock:
                bus.publish_raw(bus.key("clock"), clock_payload(sim_ns, options.rate,
                                                                paused=paused),
                                "application/json;antfield.Clock")

        player = Player(bus.publish_raw, rate=options.rate, paused=options.paused,
                        on_pause=on_pause, realtime=args.realtime)
        previous = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGINT, lambda *_: player.stop())
        signal.signal(signal.SIGTERM, lambda *_: player.stop())
        try:
            t0 = time.perf_counter()
            with _keys(player):
                stats = player.run(items)
            elapsed = time.perf_counter() - t0
        finally:
            signal.signal(signal.SIGINT, previous)
    summary = stats.as_dict()
    summary["elapsed_s"] = elapsed
    summary["window_ns"] = [window.start_ns, window.end_ns]
    if args.json:
        print(json.dumps(summary, separators=(",", ":")))
    else:
        err = summary["timing_error_us"]
        assert isinstance(err, dict)
        print(f"replayed {stats.published} messages ({stats.clock_ticks} clock ticks, "
              f"{stats.loops} pass(es)) in {elapsed:.2f} s; timing error p50 "
              f"{err['p50']:.0f} us, p99 {err['p99']:.0f} us, max {err['max']:.0f} us"
              + ("; stopped" if stats.cancelled else ""))
    return 0


def _wait_for_subscriber(bus: Any, keys: list[str], timeout: float) -> bool:
    """Wait (at most ``timeout`` s) until some subscriber matches one of the replayed
    ``keys`` that the bus can check (registered topics in its namespace); True if one did.
    A Zenoh peer sends a new session all its subscriptions at once, so once one is matched
    the others of the nodes already connected are known too and the first message reaches
    them. Checking a key also declares its publisher, which the first publication would
    otherwise do while its item is due (about 2 ms)."""
    names = []
    for key in keys:
        parts = key.split("/", 2)
        if len(parts) == 3 and parts[1] == bus.namespace and parts[2] in TOPICS:
            names.append(parts[2])
    if timeout <= 0 or not names:
        if timeout > 0:
            print(f"replay: no replayed topic is a known topic in namespace {bus.namespace!r}; "
                  "publishing without waiting for subscribers", file=sys.stderr)
        return False
    deadline = time.monotonic() + timeout
    while True:
        for name in names:
            left = deadline - time.monotonic()
            if bus.wait_for_subscribers(name, max(0.0, min(left, 0.01))):
                return True
        if time.monotonic() >= deadline:
            print(f"replay: no subscriber within {timeout:g} s; publishing anyway",
                  file=sys.stderr)
            return False
