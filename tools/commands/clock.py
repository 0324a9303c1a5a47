"""``antfield clock status|pause|resume|speed X``: a running graph's simulation clock."""

from __future__ import annotations

import argparse
import time
from typing import Any

from stack.messages import antfield as af
from stack.messages.topics import CLOCK, CLOCK_CONTROL
from stack.transport.config import add_transport_arguments, transport_config_from_args
from stack.transport.namespaces import add_namespace_arguments, one_namespace
from stack.transport.zenoh_bus import ZenohBus
from tools.argtypes import positive_float


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "clock",
        help="show, pause, resume or re-speed a running graph's simulation clock",
        description="Talk to the clock master of a running graph (the sensor simulator of a "
        "launch with use_sim_time): every node on simulated time stops with a paused clock "
        "and runs at the clock's real-time factor. A request is sent on clock/control and "
        "confirmed by the master's next clock message.",
        epilog="Example: antfield clock pause -n demo; antfield clock speed 1 -n demo",
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    for name, text in (("status", "print the clock once"), ("pause", "stop simulated time"),
                       ("resume", "let simulated time run again"),
                       ("speed", "set the real-time factor")):
        v = verbs.add_parser(name, help=text, description=text)
        if name == "speed":
            v.add_argument("factor", type=positive_float, help="real-time factor, > 0 (e.g. 4)")
        add_namespace_arguments(v, spans=False)
        v.add_argument("--timeout", type=positive_float, default=3.0,
                       help="seconds to wait for the master (default 3)")
        add_transport_arguments(v)
        v.set_defaults(func=run)


def _describe(c: af.Clock) -> str:
    state = "paused" if c.paused else f"running at {c.rate:g}x"
    return f"clock {state}, t = {c.sim_time_ns / 1e9:.2f} s"


def _done(verb: str, c: af.Clock, factor: float | None) -> bool:
    if verb == "pause":
        return c.paused
    if verb == "resume":
        return not c.paused
    if verb == "speed":
        return factor is not None and abs(c.rate - factor) <= 1e-9 * max(1.0, factor)
    return True


def run(args: argparse.Namespace) -> int:
    factor: float | None = getattr(args, "factor", None)
    if args.verb == "speed" and (factor is None or not 0.0 < factor <= 1000.0):
        print(f"antfield clock speed: the factor must be in (0, 1000], got {factor}")
        return 2
    namespace = one_namespace(args.namespace)
    key = f"antfield/{namespace}/{CLOCK.name}"
    with ZenohBus(transport_config_from_args(args), namespace=namespace) as bus:
        clocks = bus.subscribe(CLOCK)
        deadline = time.monotonic() + args.timeout
        first = clocks.get(timeout=args.timeout)
        if first is None:
            print(f"no clock on {key} within {args.timeout:g} s (is a graph with use_sim_time "
                  "running? check --namespace and --connect)")
            return 1
        if args.verb == "status" or _done(args.verb, first.msg, factor):
            print(_describe(first.msg))
            return 0
        bus.wait_for_subscribers(CLOCK_CONTROL, max(0.0, deadline - time.monotonic()))
        request = af.ClockControl(stamp_ns=time.time_ns(), action=args.verb, speed=factor)
        bus.publish(CLOCK_CONTROL, request)
        resend = time.monotonic() + 0.5
        while (left := deadline - time.monotonic()) > 0:
            sample = clocks.get(timeout=min(left, 0.1))
            if sample is not None and _done(args.verb, sample.msg, factor):
                print(_describe(sample.msg))
                return 0
            if time.monotonic() >= resend:  # the request is idempotent: ask again
                bus.publish(CLOCK_CONTROL, request.model_copy(update={"stamp_ns": time.time_ns()}))
                resend = time.monotonic() + 0.5
        print(f"the clock master on {key} did not confirm '{args.verb}' within "
              f"{args.timeout:g} s")
        return 1
