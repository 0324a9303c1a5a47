"""The simulated MAVLink rover as a process: :class:`RoverAutopilot` behind a MAVLink URL.

``python -m robot_sim.nodes.mavlink_rover --url udpout:127.0.0.1:14550`` runs the
autopilot at a fixed step (default 50 Hz of simulated time per wall step), answers
every datagram as soon as it arrives, and sends MAVLink 2 (optionally signed). The
loop itself is :func:`run_rover`, which a bus node wraps to publish ``sim/truth``
through ``on_step``.
"""

from __future__ import annotations

import argparse
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from robot_sim.mavlink_rover import AutopilotConfig, RoverAutopilot
from robot_sim.rover import RoverState
from stack.errors import AntfieldError
from stack.vehicle.mavlink_link import (
    FrameParser,
    is_datagram,
    open_connection,
    read_available,
    signing_key_from_text,
)


def run_rover(
    autopilot: RoverAutopilot,
    url: str,
    *,
    rate_hz: float = 50.0,
    signing_key: bytes | None = None,
    position_noise_m: float = 0.0,
    seed: int | None = None,
    stop: threading.Event | None = None,
    on_step: Callable[[RoverState], None] | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Serve ``autopilot`` on ``url`` until ``stop`` is set."""
    stop = stop if stop is not None else threading.Event()
    cfg = autopilot.config
    conn = open_connection(
        url, source_system=cfg.system_id, source_component=cfg.component_id,
        signing_key=signing_key,
    )
    parser = FrameParser(conn.mav, is_datagram(conn))
    rng = np.random.default_rng(seed)
    step = 1.0 / rate_hz

    def send(msgs: list[Any]) -> None:
        for m in msgs:
            if position_noise_m > 0 and m.get_type() == "LOCAL_POSITION_NED":
                m.x += float(rng.normal(0.0, position_noise_m))
                m.y += float(rng.normal(0.0, position_noise_m))
            conn.mav.send(m)

    try:
        next_t = clock()
        while not stop.is_set():
            now = clock()
            if now >= next_t:
                send(autopilot.tick(now, step))
                if on_step is not None:
                    on_step(autopilot.truth())
                next_t += step
                if next_t < now - 5 * step:  # fell far behind (e.g. SIGSTOP): resynchronise
                    next_t = now + step
                continue
            ready, _, _ = select.select([conn.fd], [], [], min(next_t - now, 0.1))
            if not ready:
                continue
            for _ in range(256):
                data = read_available(conn)
                if not data:
                    break
                for msg in parser.feed(data):
                    send(autopilot.handle(msg, clock()))
    finally:
        conn.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="mavlink_rover", description="Simulated ArduPilot-like rover speaking MAVLink 2."
    )
    p.add_argument("--url", default="udpout:127.0.0.1:14550", help="pymavlink connection URL")
    p.add_argument("--seed", type=int, default=None, help="seed of the telemetry noise")
    p.add_argument("--signing-key", default=None,
                   help="MAVLink 2 signing key: 64 hex digits or a passphrase")
    p.add_argument("--rate-hz", type=float, default=50.0, help="simulation step rate")
    p.add_argument("--system-id", type=int, default=1)
    p.add_argument("--estimate-delay-s", type=float, default=2.0,
                   help="seconds in INITIALISING before the position estimate exists")
    p.add_argument("--start", default="0,0,0", help="map start pose X,Y,YAW")
    p.add_argument("--origin", default=None,
                   help="map pose X,Y,YAW of the EKF origin (default: start, yaw 0)")
    p.add_argument("--position-noise-m", type=float, default=0.0)
    p.add_argument("--arm-refusal", default=None,
                   help="refuse every arm with this PreArm reason (fault injection)")
    return p


def _pose(text: str, what: str) -> tuple[float, float, float]:
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3:
        raise AntfieldError(f"--{what} must be X,Y,YAW, got {text!r}")
    return parts[0], parts[1], parts[2]


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = AutopilotConfig(
            system_id=args.system_id,
            estimate_delay_s=args.estimate_delay_s,
            start=_pose(args.start, "start"),
            origin=None if args.origin is None else _pose(args.origin, "origin"),
            arm_refusal=args.arm_refusal,
        )
        key = None if args.signing_key is None else signing_key_from_text(args.signing_key)
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        run_rover(
            RoverAutopilot(config), args.url, rate_hz=args.rate_hz, signing_key=key,
            position_noise_m=args.position_noise_m, seed=args.seed, stop=stop,
        )
    except AntfieldError as err:
        print(f"mavlink_rover: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
