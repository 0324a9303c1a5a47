"""The simulated MAVLink rover as a process: :class:`RoverAutopilot` behind a MAVLink URL.

``python -m robot_sim.nodes.mavlink_rover --url udpout:127.0.0.1:14550`` (or ``antfield
node mavlink_rover ...``) runs the autopilot at a fixed step (default 50 Hz of
simulated time), answers every datagram as soon as it arrives, and sends MAVLink 2.
Its ``udpout`` socket binds loopback and is connected to the bridge's port, so it hears
nobody else; with a key (``signing_key_file``, or the run-local ``run_key_dir`` the
demo shares with the bridge) it signs and verifies as ArduPilot does
(docs/mavlink.md#trust). The loop itself is :func:`run_rover`; :class:`MavlinkRoverNode`
wraps it as a bus node that publishes the rover's *true* pose on ``sim/truth``, for
the simulation only and apart from the vehicle's own estimate, which reaches the graph
as the bridge's ``odom``. ``--no-bus`` serves MAVLink alone. The rover's flags
(``--url``, ``--start``, ...) are its parameters and override ``--params-json``; the
common node flags (``--name``, ``--namespace``, transport) are those of
:mod:`stack.nodes.base`. In a graph with ``use_sim_time`` the rover steps on the graph's
simulation clock, as the direct rover and the world do: a paused, stalled or starved
clock master holds the rover too, instead of letting it drive on through a world that
stands still. Otherwise (``--no-bus``, wall-time graphs) ``speed`` runs the rover's own
clock at a real-time factor.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import select
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, field_validator

from robot_sim.mavlink_rover import AutopilotConfig, Frame, RoverAutopilot, read_parm
from robot_sim.rover import RoverLimits, RoverState
from stack.errors import AntfieldError, ConfigError
from stack.maps.scenario import load_scenario
from stack.messages.convert import pose_in_frame
from stack.messages.topics import SIM_TRUTH
from stack.nodes.base import Node, NodeParams, parse_params, run_node
from stack.nodes.clock import NodeClock
from stack.transport.bus import BaseBus
from stack.vehicle.mavlink_link import (
    FrameParser,
    is_datagram,
    open_connection,
    read_available,
    set_signing,
)
from stack.vehicle.signing import key_from_params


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
    time_scale: float = 1.0,
    linger_s: float = 0.0,
    counters: dict[str, int] | None = None,
    on_bound: Callable[[tuple[str, int]], None] | None = None,
) -> None:
    """Serve ``autopilot`` on ``url`` until ``stop`` is set. ``clock`` gives simulated
    seconds; ``time_scale`` is how many of them pass per wall second (the waits are
    divided by it), so a clock at a real-time factor keeps the step at ``rate_hz``.
    After ``stop`` the rover keeps serving up to ``linger_s`` wall seconds, until it has
    been disarmed for 0.2 s: a launcher stops every node at once, and the bridge's HOLD,
    disarm and last HEARTBEAT request should reach the vehicle as they reach a real one.

    Signing as ArduPilot does it: with ``signing_key`` every frame goes out signed and
    only frames signed with the key are taken; a SETUP_SIGNING addressed to the rover
    (and so, once a key is set, signed with it) sets a new key, or with an all-zero key
    turns signing off. ``counters`` (a node's status counters) gets the frames dropped:
    ``bad_frames``, ``unsigned_dropped``, ``bad_signature_dropped``; ``on_bound`` the
    socket's local address once it has one."""
    stop = stop if stop is not None else threading.Event()
    cfg = autopilot.config
    conn = open_connection(
        url, source_system=cfg.system_id, source_component=cfg.component_id,
        signing_key=signing_key,
    )
    parser = FrameParser(conn.mav, is_datagram(conn))
    rng = np.random.default_rng(seed)
    step = 1.0 / rate_hz
    bound = False

    def count() -> None:
        nonlocal bound
        if counters is not None:
            counters.update(bad_frames=parser.bad_frames, unsigned_dropped=parser.unsigned,
                            bad_signature_dropped=parser.bad_signature,
                            signing=int(conn.mav.signing.secret_key is not None))
        if not bound and on_bound is not None:
            with contextlib.suppress(OSError):
                host, port = conn.port.getsockname()[:2]
                if port:
                    bound = True
                    on_bound((str(host), int(port)))

    def setup_signing(msg: Any) -> bool:
        if msg.get_type() != "SETUP_SIGNING" or msg.target_system not in (0, cfg.system_id) \
                or msg.target_component not in (0, cfg.component_id):
            return False
        set_signing(conn, bytes(msg.secret_key), initial_timestamp=int(msg.initial_timestamp))
        return True

    def send(msgs: list[Any]) -> None:
        for m in msgs:
            if position_noise_m > 0 and m.get_type() == "LOCAL_POSITION_NED":
                m.x += float(rng.normal(0.0, position_noise_m))
                m.y += float(rng.normal(0.0, position_noise_m))
            conn.mav.send(m)

    count()  # a udpout socket is bound and connected already
    try:
        next_t = clock()
        stopped_at: float | None = None
        disarmed_at: float | None = None
        while True:
            if stop.is_set():
                wall = time.monotonic()
                if stopped_at is None:
                    stopped_at = wall
                if disarmed_at is None and not autopilot.armed:
                    disarmed_at = wall  # answer what follows the disarm for a moment
                if wall - stopped_at >= linger_s or (
                    disarmed_at is not None and wall - disarmed_at >= min(0.2, linger_s)
                ):
                    break
            now = clock()
            if now >= next_t:
                send(autopilot.tick(now, step))
                count()
                if on_step is not None:
                    on_step(autopilot.truth())
                next_t += step
                if next_t < now - 5 * step:  # fell far behind (e.g. SIGSTOP): resynchronise
                    next_t = now + step
                continue
            wait = min(next_t - now, 0.1) / time_scale
            ready, _, _ = select.select([conn.fd], [], [], wait)
            if not ready:
                continue
            for _ in range(256):
                data = read_available(conn)
                if not data:
                    break
                for msg in parser.feed(data):
                    if not setup_signing(msg):
                        send(autopilot.handle(msg, clock()))
            count()
    finally:
        conn.close()


def scenario_pose(path: str) -> tuple[float, float, float]:
    """A scenario's start as a map pose: the start cell's centre, heading the scenario's
    ``sim.start_yaw_rad`` or else toward the goal."""
    sc = load_scenario(path)
    x, y = sc.grid.centre(sc.start)
    yaw = None if sc.spec is None else sc.spec.sim.start_yaw_rad
    if yaw is None:
        gx, gy = sc.grid.centre(sc.goal)
        yaw = math.atan2(gy - y, gx - x)
    return float(x), float(y), float(yaw)


def _pose_value(value: Any) -> Any:
    if isinstance(value, str):
        if value.strip().lower() in ("", "none", "null", "default"):
            return None
        return _pose(value, "pose")
    return value


class MavlinkRoverParams(NodeParams):
    """Parameters of the simulated MAVLink rover node."""

    url: str = Field("udpout:127.0.0.1:14550", description="pymavlink connection URL")
    scenario: str | None = Field(None, description="scenario file: start pose and rover limits")
    start: tuple[float, float, float] | None = Field(
        None, description="map start pose X,Y,YAW (default: the scenario's start, else 0,0,0)"
    )
    origin: tuple[float, float, float] | None = Field(
        None, description="map pose X,Y,YAW of the EKF origin (default: start, yaw 0)"
    )
    system_id: int = Field(1, ge=1, le=255)
    estimate_delay_s: float = Field(2.0, ge=0)
    rate_hz: float = Field(50.0, gt=0, description="simulation steps per simulated second")
    position_noise_m: float = Field(0.0, ge=0)
    seed: int | None = None
    signing_key: str | None = Field(None, description="MAVLink 2 key: 64 hex digits or a "
                                    "passphrase (prefer signing_key_file)")
    signing_key_file: str | None = Field(
        None, description="MAVLink 2 key file (antfield keys init DIR writes DIR/mavlink.key)")
    run_key_dir: str | None = Field(
        None, description="no key given: sign with DIR/mavlink.key, made (mode 0600) if "
        "missing, a run-local key the bridge reads too")
    arm_refusal: str | None = Field(None, description="refuse every arm with this reason")
    frame: Frame = Field("unicycle", description="unicycle (the scenario's rover limits), "
                         "or ArduPilot SITL's rover (Ackermann) or rover-skid response")
    parm: str | None = Field(None, description="ArduPilot parameter files, comma-separated "
                             "(as SITL's --defaults), over the frame's own values")
    vehicle_params: dict[str, float] = Field(
        default_factory=dict, description="ArduPilot parameters NAME: value, over --parm")
    publish_truth: bool = Field(True, description="true pose on sim/truth (simulation only)")
    truth_rate_hz: float = Field(20.0, gt=0)
    speed: float = Field(1.0, gt=0, description="real-time factor of the rover's own clock")
    linger_s: float = Field(0.9, ge=0, description="after a stop request, keep serving an "
                            "armed rover this long (wall s) so the bridge can HOLD + disarm")

    @field_validator("start", "origin", mode="before")
    @classmethod
    def _poses(cls, v: Any) -> Any:
        return _pose_value(v)

    def autopilot_config(self) -> AutopilotConfig:
        start = self.start
        limits = RoverLimits()
        if self.scenario:
            sc = load_scenario(self.scenario)
            if sc.spec is not None:
                limits = sc.spec.rover
            if start is None:
                start = scenario_pose(self.scenario)
        return AutopilotConfig(
            system_id=self.system_id,
            estimate_delay_s=self.estimate_delay_s,
            start=start if start is not None else (0.0, 0.0, 0.0),
            origin=self.origin,
            arm_refusal=self.arm_refusal,
            limits=limits,
            frame=self.frame,
            params=self.ardupilot_params(),
        )

    def ardupilot_params(self) -> dict[str, float]:
        """The ``--parm`` files' parameters, in order, then ``vehicle_params``."""
        out: dict[str, float] = {}
        for name in (self.parm or "").split(","):
            if name.strip():
                try:
                    text = Path(name.strip()).read_text(encoding="utf-8")
                except OSError as err:
                    raise ConfigError(f"--parm {name.strip()}: {err.strerror}") from None
                out.update(read_parm(text))
        out.update(self.vehicle_params)
        return out

    def key(self) -> bytes | None:
        """The signing key in force (:func:`~stack.vehicle.signing.key_from_params`)."""
        return key_from_params("mavlink_rover", self.signing_key, self.signing_key_file,
                               self.run_key_dir)


def scaled_clock(speed: float) -> Callable[[], float]:
    """Monotonic seconds running at ``speed`` x wall time from now on."""
    t0 = time.monotonic()
    return lambda: t0 + (time.monotonic() - t0) * speed


class MavlinkRoverNode(Node[MavlinkRoverParams]):
    """Simulated ArduPilot-like rover speaking MAVLink 2 on a URL; publishes its true pose
    on ``sim/truth`` (for the simulator and the recording only: the vehicle's own
    estimate reaches the graph through the bridge's ``odom``)."""

    TYPE: ClassVar[str] = "mavlink_rover"
    PARAMS: ClassVar[type[NodeParams]] = MavlinkRoverParams
    PUBLISHES = ("sim/truth", "node/status")
    SUBSCRIBES = ()

    def __init__(
        self,
        bus: BaseBus,
        params: MavlinkRoverParams,
        *,
        name: str | None = None,
        use_sim_time: bool = False,
        clock: NodeClock | None = None,
    ) -> None:
        super().__init__(bus, params, name=name, use_sim_time=use_sim_time, clock=clock)
        self.autopilot = RoverAutopilot(params.autopilot_config())
        self.signing_key = params.key()  # a bad key file ends the node before it serves
        self.bound: tuple[str, int] | None = None
        """The MAVLink socket's local address, once bound."""
        self.fatal: AntfieldError | None = None
        self._truth: RoverState | None = None
        self._rover_stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def rate_hz(self) -> float:
        return self.params.truth_rate_hz

    def setup(self) -> None:
        self._thread = threading.Thread(target=self._serve, name="mavlink-rover", daemon=True)
        self._thread.start()

    def _sim_seconds(self) -> float:
        return self.clock.now_ns() / 1e9

    def _serve(self) -> None:
        p = self.params
        clock = self._sim_seconds if self.use_sim_time else scaled_clock(p.speed)
        try:
            run_rover(
                self.autopilot, p.url, rate_hz=p.rate_hz, signing_key=self.signing_key,
                position_noise_m=p.position_noise_m, seed=p.seed, stop=self._rover_stop,
                on_step=self._on_step, clock=clock, time_scale=p.speed,
                linger_s=p.linger_s, counters=self.counters, on_bound=self._on_bound,
            )
        except AntfieldError as err:
            self.fatal = err
            self.request_stop()

    def _on_step(self, state: RoverState) -> None:
        self._truth = state

    def _on_bound(self, address: tuple[str, int]) -> None:
        self.bound = address

    def tick(self, now_ns: int) -> None:
        state = self._truth
        if state is None or not self.params.publish_truth:
            return
        self.publish(SIM_TRUTH, pose_in_frame(state.pose, max(now_ns, 0)))
        self.count("truth")
        self.counters["mode"] = int(self.autopilot.mode)
        self.counters["armed"] = int(self.autopilot.armed)

    def on_stop(self) -> None:
        self._rover_stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.params.linger_s + 1.0)


_FLAGS: tuple[tuple[str, str, Callable[[str], Any]], ...] = (
    ("--url", "url", str),
    ("--scenario", "scenario", str),
    ("--seed", "seed", int),
    ("--signing-key", "signing_key", str),
    ("--signing-key-file", "signing_key_file", str),
    ("--rate-hz", "rate_hz", float),
    ("--system-id", "system_id", int),
    ("--estimate-delay-s", "estimate_delay_s", float),
    ("--start", "start", str),
    ("--origin", "origin", str),
    ("--position-noise-m", "position_noise_m", float),
    ("--arm-refusal", "arm_refusal", str),
    ("--speed", "speed", float),
    ("--frame", "frame", str),
    ("--parm", "parm", str),
)


def build_parser() -> argparse.ArgumentParser:
    """The rover's own flags (each one a parameter; they override ``--params-json``)."""
    p = argparse.ArgumentParser(add_help=False)
    for flag, dest, typ in _FLAGS:
        p.add_argument(flag, dest=dest, type=typ, default=None)
    p.add_argument("--no-truth", action="store_true", help="do not publish sim/truth")
    p.add_argument("--no-bus", action="store_true",
                   help="a bare MAVLink process: no bus, no sim/truth")
    return p


def _pose(text: str, what: str) -> tuple[float, float, float]:
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3:
        raise ConfigError(f"--{what} must be X,Y,YAW, got {text!r}")
    return parts[0], parts[1], parts[2]


def _merge_params(argv: list[str], own: argparse.Namespace) -> list[str]:
    """``argv`` with the rover's own flags folded into ``--params-json``."""
    given = {dest: getattr(own, dest) for _, dest, _ in _FLAGS if getattr(own, dest) is not None}
    if own.no_truth:
        given["publish_truth"] = False
    out, params, i = [], "{}", 0
    while i < len(argv):
        if argv[i] == "--params-json" and i + 1 < len(argv):
            params, i = argv[i + 1], i + 2
            continue
        if argv[i].startswith("--params-json="):
            params = argv[i].split("=", 1)[1]
        else:
            out.append(argv[i])
        i += 1
    try:
        data = json.loads(params)
    except json.JSONDecodeError as err:
        raise ConfigError(f"mavlink_rover: --params-json is not valid JSON: {err}") from None
    if not isinstance(data, dict):
        raise ConfigError("mavlink_rover: --params-json must be a JSON object")
    data.update(given)
    return [*out, "--params-json", json.dumps(data)]


def _run_bare(argv: list[str]) -> int:
    """Serve the rover without a bus (``--no-bus``) until SIGINT or SIGTERM."""
    params = parse_params(MavlinkRoverParams, argv[argv.index("--params-json") + 1],
                          "mavlink_rover")
    key = params.key()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    run_rover(
        RoverAutopilot(params.autopilot_config()), params.url, rate_hz=params.rate_hz,
        signing_key=key, position_noise_m=params.position_noise_m, seed=params.seed,
        stop=stop, clock=scaled_clock(params.speed), time_scale=params.speed,
        linger_s=params.linger_s,
    )
    return 0


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    """``mavlink_rover [--url URL] [--start X,Y,YAW] ... [node flags]``; 2 on a bad
    parameter, 1 when the rover could not serve its URL."""
    own, rest = build_parser().parse_known_args(list(sys.argv[1:] if argv is None else argv))
    nodes: list[MavlinkRoverNode] = []
    try:
        merged = _merge_params(rest, own)
        if own.no_bus:
            return _run_bare(merged)
    except AntfieldError as err:
        print(f"mavlink_rover: error: {err}", file=sys.stderr)
        return 2

    def ready(node: Node[Any]) -> None:
        assert isinstance(node, MavlinkRoverNode)
        nodes.append(node)

    code = run_node(MavlinkRoverNode, merged, bus=bus, on_ready=ready)
    if code == 0 and nodes and nodes[0].fatal is not None:
        print(f"mavlink_rover: error: {nodes[0].fatal}", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
