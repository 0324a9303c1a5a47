"""``antfield bench record``: recorder throughput and loss, and replay timing, on loopback Zenoh.

Three phases in one run, each against its own fresh processes on ``tcp/127.0.0.1``:

1. baseline: a bare Zenoh subscriber process that only counts, fed by the same paced
   publisher (what the bus itself delivers on this machine);
2. recorder: ``python -m stack.nodes.recorder`` fed the same way; its file is counted and its
   own drop report read;
3. replay: a recording of 1 KiB messages at 500 Hz played at rate 1 by the replay player
   at normal priority (``--replay-realtime``: as SCHED_FIFO), after a subscriber process is
   matched. Timing error = when the player's publish call returned - when the item was due
   (the replay's own error, what the goal means), p50/p99/max; beside it the error at the
   subscriber (arrival - due, CLOCK_MONOTONIC in both processes), which adds Zenoh's
   delivery and the subscriber's wake-up. Also reported: the load average before and the
   CPU time the hypervisor stole during the phase (/proc/stat), which no guest priority
   avoids: on a shared VM it explains most of a bad p99.

Messages are 1 KiB ``foxglove.Log`` payloads on ``antfield/bench/log`` (validated by the
recorder), published at ``--rate`` msg/s for ``--seconds`` s in 1 ms batches.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from tools.bench import _report as report
from tools.bench._host import StealMeter

ROOT = Path(__file__).resolve().parents[2]
KEY = "antfield/bench/log"
ENCODING = "application/json;foxglove.Log"

_SESSION = r"""
port = sys.argv[1]
c = zenoh.Config()
for k, v in [("scouting/multicast/enabled", "false"), ("scouting/delay", "0"),
             ("mode", '"peer"'), ("listen/endpoints", f'["tcp/127.0.0.1:{port}"]'),
             ("connect/endpoints", "[]")]:
    c.insert_json5(k, v)
s = zenoh.open(c)
"""
"""A child's plain Zenoh peer session listening on ``sys.argv[1]`` (the bus's config)."""

_BASELINE = r"""
import os, sys, zenoh
""" + _SESSION + r"""n = [0]
def cb(sample):
    sample.payload.to_bytes()
    n[0] += 1
sub = s.declare_subscriber("antfield/**", cb)
ack = s.declare_publisher("antfield/bench_ack/count")
print("ready", flush=True)
for line in sys.stdin:
    if line.strip() == "count":
        print(n[0], flush=True)
    else:
        break
os._exit(0)
"""

_ARRIVALS = r"""
import os, sys, time, zenoh
""" + _SESSION + r"""arrivals = []
clock = time.perf_counter_ns
sub = s.declare_subscriber("antfield/**", lambda sample: arrivals.append(clock()))
print("ready", flush=True)
sys.stdin.readline()
print(" ".join(map(str, arrivals)), flush=True)
os._exit(0)
"""


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "record",
        help="recorder throughput and loss beside a raw Zenoh subscriber; replay timing",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--seconds", type=float, default=30.0, help="seconds per phase (default 30)")
    p.add_argument("--rate", type=int, default=20_000, help="messages per second (default 20000)")
    p.add_argument("--size", type=int, default=1024, help="payload bytes (default 1024)")
    p.add_argument("--replay-seconds", type=float, default=5.0, help="replay phase length")
    p.add_argument("--replay-realtime", action="store_true",
                   help="play the replay phase as SCHED_FIFO (default: normal priority)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "record")
    p.set_defaults(func=run)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _payload(size: int, i: int) -> bytes:
    from stack.messages import foxglove as fg
    from stack.messages.topics import encode

    base = encode(fg.Log(timestamp=fg.Time.from_ns(time.time_ns()), level=fg.LogLevel.INFO,
                         message="", name=f"bench{i % 10}"))
    pad = max(0, size - len(base))
    return encode(fg.Log(timestamp=fg.Time.from_ns(time.time_ns()), level=fg.LogLevel.INFO,
                         message="x" * pad, name=f"bench{i % 10}"))


def _publish(bus: Any, rate: int, seconds: float, payloads: list[bytes]) -> tuple[int, float]:
    """Publish at ``rate`` msg/s in 1 ms batches; returns (count, achieved msg/s)."""
    batch = max(1, rate // 1000)
    total = int(rate * seconds)
    sent = 0
    wait = threading.Event()
    t0 = time.perf_counter()
    while sent < total:
        for _ in range(min(batch, total - sent)):
            bus.publish_raw(KEY, payloads[sent % len(payloads)], ENCODING)
            sent += 1
        ahead = t0 + sent / rate - time.perf_counter()
        if ahead > 0:
            wait.wait(ahead)
    elapsed = time.perf_counter() - t0
    return sent, sent / elapsed


def _lines(proc: subprocess.Popen[str]) -> queue.Queue[str]:
    q: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            q.put(line.rstrip("\n"))

    threading.Thread(target=read, daemon=True).start()
    return q


def _bus(port: int) -> Any:
    from stack.transport.config import TransportConfig
    from stack.transport.zenoh_bus import ZenohBus

    return ZenohBus(TransportConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=()), "bench")


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _matched(bus: Any, timeout: float = 10.0) -> None:
    """Wait until the far side's subscription has reached ``bus``: publications after that
    arrive from the first one."""
    if not bus.wait_for_subscribers("log", timeout):
        raise RuntimeError(f"no subscriber of {KEY} reached the bench within {timeout:g} s")


def _percentiles_us(data_ns: list[int]) -> dict[str, float]:
    if not data_ns:
        return {"p50_us": 0.0, "p99_us": 0.0, "max_us": 0.0}
    d = sorted(data_ns)

    def at(q: float) -> float:
        return d[min(len(d) - 1, round(q / 100 * (len(d) - 1)))] / 1e3

    return {"p50_us": at(50), "p99_us": at(99), "max_us": d[-1] / 1e3}


def baseline(rate: int, seconds: float, payloads: list[bytes]) -> dict[str, Any]:
    port = _port()
    proc = subprocess.Popen([sys.executable, "-c", _BASELINE, str(port)], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    lines = _lines(proc)
    try:
        assert lines.get(timeout=20) == "ready"
        with _bus(port) as bus:
            assert proc.stdin is not None

            def count(timeout: float) -> int:
                assert proc.stdin is not None
                proc.stdin.write("count\n")
                proc.stdin.flush()
                return int(lines.get(timeout=max(timeout, 5.0)))

            _matched(bus)
            before = count(5)
            sent, achieved = _publish(bus, rate, seconds, payloads)
            deadline = time.monotonic() + 10
            got = count(5) - before
            while got < sent and time.monotonic() < deadline:
                threading.Event().wait(0.1)
                got = count(5) - before
        return {"sent": sent, "received": got, "lost": sent - got, "publish_rate": achieved}
    finally:
        if proc.stdin is not None:
            try:
                proc.stdin.write("quit\n")
                proc.stdin.flush()
            except OSError:
                pass
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()


def recorder(rate: int, seconds: float, payloads: list[bytes], out: Path) -> dict[str, Any]:
    port = _port()
    argv = [sys.executable, "-m", "stack.nodes.recorder", "-o", str(out), "--overwrite",
            "--listen", f"tcp/127.0.0.1:{port}", "--cfg", "connect/endpoints:[]",
            "--status-period", "0.2", "--exclude", "antfield/default/node/status", "--json",
            "--all-namespaces"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    lines = _lines(proc)
    try:
        ready = lines.get(timeout=20)
        if not ready.startswith("antfield-recorder ready"):
            raise RuntimeError(f"recorder did not start: {ready}")
        with _bus(port) as bus:
            status = bus.subscribe_raw("antfield/default/node/status")

            def written(key: str, timeout: float) -> int:
                raw = status.get(timeout=timeout)
                last = 0
                while raw is not None:
                    last = json.loads(raw.payload)["counters"].get(f"written:{key}", 0)
                    raw = status.poll()
                return last

            _matched(bus)
            cpu0 = _cpu_s(proc.pid)
            t0 = time.perf_counter()
            sent, achieved = _publish(bus, rate, seconds, payloads)
            deadline = time.monotonic() + 20
            while written(KEY, 0.2) < sent and time.monotonic() < deadline:
                pass
            busy_s = time.perf_counter() - t0
            cpu_s = _cpu_s(proc.pid) - cpu0
            drain_s = busy_s - seconds
        os.kill(proc.pid, signal.SIGINT)
        proc.wait(60)
        report: dict[str, Any] = {}
        while not lines.empty():
            line = lines.get()
            if line.startswith("{"):
                report = json.loads(line)
        topic = report.get("topics", {}).get(KEY, {})
        from stack.recording import inspect

        info = inspect(out)
        in_file = next((t.message_count for t in info.topics if t.topic == KEY), 0)
        return {"sent": sent, "written": topic.get("written", 0), "in_file": in_file,
                "dropped": topic.get("dropped", 0), "invalid": topic.get("invalid", 0),
                "bus_dropped": report.get("bus_dropped", 0), "publish_rate": achieved,
                "file_complete": info.complete, "file_bytes": info.size_bytes,
                "drain_after_s": max(0.0, drain_s), "sustained_rate": in_file / busy_s,
                "cpu_percent": 100.0 * cpu_s / busy_s}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def _noting_clock(targets: list[int]) -> Any:
    """The player's real clock, appending each item's due time to ``targets``."""
    from stack.recording.replay import MonotonicClock

    class NotingClock(MonotonicClock):
        def sleep_until(self, t_ns: int, cancel: threading.Event) -> None:
            targets.append(t_ns)
            super().sleep_until(t_ns, cancel)

    return NotingClock()


def replay_timing(seconds: float, size: int, tmp: Path, *, realtime: bool = False
                  ) -> dict[str, Any]:
    from stack.recording.replay import Player, ReplayOptions, plan_replay
    from stack.recording.writer import McapRecorder

    path = tmp / "replay.mcap"
    payload = _payload(size, 0)
    t0 = time.time_ns()
    with McapRecorder(path, overwrite=True) as rec:
        for i in range(int(seconds * 500)):
            t = t0 + i * 2_000_000 + (i * 7919 % 500_000)  # 500 Hz with deterministic jitter
            rec.write_message(KEY, "foxglove.Log", b"", "json", payload, t, t)
    port = _port()
    proc = subprocess.Popen([sys.executable, "-c", _ARRIVALS, str(port)], cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    lines = _lines(proc)
    arrivals: list[int] = []
    try:
        assert lines.get(timeout=20) == "ready"
        with _bus(port) as bus:
            _matched(bus)
            _, items = plan_replay([path], ReplayOptions(rate=1.0))
            targets: list[int] = []
            player = Player(bus.publish_raw, _noting_clock(targets), realtime=realtime)
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
            meter = StealMeter()
            stats = player.run(items)
            stolen = meter.percent / 100.0
            threading.Event().wait(0.5)  # the last ones arrive
        assert proc.stdin is not None
        proc.stdin.write("quit\n")
        proc.stdin.flush()
        arrivals = [int(x) for x in lines.get(timeout=10).split()]
    finally:
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    at_sub = [a - t for a, t in zip(arrivals, targets, strict=False)]
    return {"messages": stats.published, "received": len(arrivals),
            "realtime": player.realtime_granted, "load_1min": load,
            "steal_percent": 100.0 * stolen, "gc_collections": stats.gc_collections,
            **_percentiles_us(stats.lateness_ns),
            "subscriber": _percentiles_us(at_sub)}


def run(args: argparse.Namespace) -> int:
    payloads = [_payload(args.size, i) for i in range(16)]
    with tempfile.TemporaryDirectory(prefix="antfield-bench-") as tmp:
        rep = replay_timing(args.replay_seconds, args.size, Path(tmp),  # first: the quietest
                            realtime=args.replay_realtime)
        base = baseline(args.rate, args.seconds, payloads)
        rec = recorder(args.rate, args.seconds, payloads, Path(tmp) / "bench.mcap")
    zero_loss = rec["in_file"] == rec["sent"] and rec["dropped"] == 0 and rec["bus_dropped"] == 0
    met_rate = rec["publish_rate"] >= 0.95 * args.rate  # the publisher shares the cores
    met_timing = rep["p99_us"] < 2000.0
    result = {
        "rate": args.rate, "seconds": args.seconds, "size": len(payloads[0]),
        "baseline": base, "recorder": rec, "replay": rep,
        "met": {"zero_loss": zero_loss, "rate": met_rate, "replay_p99_under_2ms": met_timing},
    }
    verdict = (f"zero loss: {'met' if zero_loss else 'MISSED'}; rate: "
               f"{'met' if met_rate else 'MISSED'}; replay p99 < 2 ms: "
               f"{'met' if met_timing else 'MISSED'}")
    if args.json:
        print(json.dumps(result, separators=(",", ":")))
    else:
        print(f"{args.rate} msg/s x {len(payloads[0])} B for {args.seconds:g} s")
        print(f"  baseline (raw zenoh subscriber): sent {base['sent']}, received "
              f"{base['received']}, lost {base['lost']}, publish rate {base['publish_rate']:.0f}/s")
        print(f"  recorder: sent {rec['sent']}, in file {rec['in_file']}, dropped {rec['dropped']}"
              f" (+{rec['bus_dropped']} bus queue), invalid {rec['invalid']}, publish rate "
              f"{rec['publish_rate']:.0f}/s, drained {rec['drain_after_s']:.2f} s after the "
              f"last message, file complete {rec['file_complete']}, "
              f"{rec['file_bytes'] / 1e6:.1f} MB; {rec['sustained_rate']:.0f} msg/s sustained "
              f"at {rec['cpu_percent']:.0f}% CPU")
        sub_ = rep["subscriber"]
        prio = ("SCHED_FIFO" if rep["realtime"] else
                "normal priority" + (": SCHED_FIFO not permitted" if args.replay_realtime
                                     else ""))
        print(f"  replay at rate 1 ({prio}; load {rep['load_1min']:.2f}, "
              f"{rep['steal_percent']:.1f}% CPU stolen by the host): {rep['messages']} msgs, "
              f"timing error p50 {rep['p50_us']:.0f} us, p99 {rep['p99_us']:.0f} us, max "
              f"{rep['max_us']:.0f} us; at the subscriber ({rep['received']} received) p50 "
              f"{sub_['p50_us']:.0f} us, p99 {sub_['p99_us']:.0f} us, max "
              f"{sub_['max_us']:.0f} us")
        print(f"  {verdict}")
    _markdown(args, result, len(payloads[0]), verdict)
    return 0 if zero_loss and met_rate and met_timing else 1


def _markdown(args: argparse.Namespace, result: dict[str, Any], size: int, verdict: str
              ) -> None:
    """The section of ``--markdown FILE``: the printed figures as two tables."""
    base, rec, rep = result["baseline"], result["recorder"], result["replay"]
    flow = report.Table(["phase", "sent", "received", "lost", "publish msg/s",
                         "sustained msg/s", "CPU %", "notes"], [-1, 1, 1, 1, 1, 1, 1, -1])
    flow.add("baseline: raw Zenoh subscriber", base["sent"], base["received"], base["lost"],
             f"{base['publish_rate']:.0f}", "—", "—", "")
    flow.add("recorder", rec["sent"], f"{rec['in_file']} in file",
             f"{rec['dropped']} dropped (+{rec['bus_dropped']} bus queue)",
             f"{rec['publish_rate']:.0f}", f"{rec['sustained_rate']:.0f}",
             f"{rec['cpu_percent']:.0f}",
             f"invalid {rec['invalid']}, drained {rec['drain_after_s']:.2f} s after the last "
             f"message, file complete {rec['file_complete']}, "
             f"{rec['file_bytes'] / 1e6:.1f} MB")
    timing = report.Table(["replay timing error", "messages", "p50 us", "p99 us", "max us"],
                          [-1, 1, 1, 1, 1])
    sub_ = rep["subscriber"]
    timing.add("player: publish returned - due", rep["messages"], f"{rep['p50_us']:.0f}",
               f"{rep['p99_us']:.0f}", f"{rep['max_us']:.0f}")
    timing.add("subscriber: arrival - due", rep["received"], f"{sub_['p50_us']:.0f}",
               f"{sub_['p99_us']:.0f}", f"{sub_['max_us']:.0f}")
    prio = "SCHED_FIFO" if rep["realtime"] else "normal priority"
    body = (
        f"{args.rate} msg/s x {size} B for {args.seconds:g} s per phase.\n\n"
        + flow.markdown()
        + f"\n\nReplay of {args.replay_seconds:g} s at 500 Hz, rate 1, {prio}; load "
        f"{rep['load_1min']:.2f} before, {rep['steal_percent']:.1f}% CPU stolen by the host "
        "meanwhile.\n\n"
        + timing.markdown()
        + f"\n\n{verdict}."
    )
    report.write(args, body, seeds="none (fixed payloads; the recorded replay's jitter is "
                 "deterministic).")
