"""``antfield bench record-format``: what each way of writing the Foxglove-typed topics costs.

The figures behind the choice in ``docs/recording.md``: the bus keeps its JSON, the
recorder and the live view write the Foxglove-typed topics as foxglove-sdk protobuf
(profile ``foxglove``), against writing every payload as it came (profile ``json``) or
carrying protobuf on the bus itself. Four phases, in one process unless said:

1. per message (seeded; a 360-beam scan with about 30% beams without a return, a 1 KiB
   ``foxglove.Log``, a ``FrameTransform``, the demo's ``SceneUpdate``): bytes as JSON and
   as protobuf; microseconds to encode each (what a publisher pays; protobuf by
   foxglove-sdk's encoder), to decode each into the model (what a subscriber pays), to
   transcode the bus's JSON to protobuf (what the recorder and the view pay) and to turn
   protobuf back into the bus's JSON (what replay pays). Median of ``--repeats`` runs.
2. the recording engine alone (:class:`stack.recording.recorder.Recorder` into a zstd
   file), fed batches of 1,000 samples (what the 20,000 msg/s bus hands it): messages per
   CPU second and bytes per message in the file, per profile, for the 1 KiB logs and for
   the scans.
3. live: ``python -m stack.nodes.recorder --profile P`` on loopback Zenoh, fed 1 KiB
   ``foxglove.Log`` payloads at each ``--rates`` msg/s for ``--seconds`` s (as
   ``antfield bench record``): messages sent, in the file, dropped; the recorder's CPU.
4. the demo (unless ``--no-demo``): ``antfield launch scenarios/launch/demo.yaml
   speed:=8 planner:=astar`` (driving within a second) for 8 wall seconds, recorded,
   then its bus messages written again by the engine in each profile: file size and
   engine CPU time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from tools.bench import _report as report
from tools.bench import record as rec_bench
from tools.bench._host import StealMeter

ROOT = Path(__file__).resolve().parents[2]
PROFILES = ("json", "foxglove")
SEED = 16


# --- 1. per message ----------------------------------------------------------------------------


def _messages(beams: int, seed: int) -> dict[str, tuple[Any, Any]]:
    """The measured messages: name -> (topic, model instance)."""
    from stack.messages import antfield as af
    from stack.messages import convert
    from stack.messages import foxglove as fg
    from stack.messages import topics as tp
    from stack.nav.interfaces import Pose2D

    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.2, 12.0, beams)
    ranges[rng.random(beams) < 0.3] = math.inf
    stamp = 1_700_000_000_123_456_789
    scan = fg.LaserScan(timestamp=fg.Time.from_ns(stamp), frame_id="map",
                        pose=fg.Pose.planar(3.5, 7.25, 0.4), start_angle=-math.pi,
                        end_angle=math.pi * (1 - 2 / beams), ranges=tuple(ranges.tolist()))
    log = fg.Log(timestamp=fg.Time.from_ns(stamp), level=fg.LogLevel.INFO,
                 message="x" * 930, name="bench", file="bench.py", line=42)
    tf = convert.frame_transform(Pose2D(3.5, 7.25, 0.4), stamp)
    points = [(float(x), float(y)) for x, y in rng.uniform(0, 20, (40, 2))]
    path = af.GlobalPath(stamp_ns=stamp, points=tuple(points), planner="iaco", length_m=42.0)
    obstacles = [(str(i), float(x), float(y), 0.5) for i, (x, y) in
                 enumerate(rng.uniform(0, 20, (5, 2)))]
    scene = convert.scene_from(stamp, path=path, robot=Pose2D(3.5, 7.25, 0.4),
                               obstacles=obstacles)
    return {f"LaserScan ({beams} beams)": (tp.SCAN, scan), "Log (1 KiB)": (tp.LOG, log),
            "FrameTransform": (tp.TF, tf), "SceneUpdate (demo's)": (tp.SCENE, scene)}


def _time_us(fn: Callable[[], object], repeats: int, budget_s: float = 0.05) -> float:
    """Median microseconds per call over ``repeats`` runs of about ``budget_s`` each."""
    fn()
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    n = max(1, min(20_000, int(budget_s / once)))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(runs)


def _transcode(topic: Any, payload: bytes) -> bytes:
    """What the recorder does with a Foxglove-typed payload: decode, encode as protobuf."""
    from stack.messages import foxglove_proto as fp
    from stack.messages import topics as tp

    return fp.encode_proto(tp.decode(topic, payload), payload)


def per_message(beams: int, repeats: int) -> list[dict[str, Any]]:
    from stack.messages import foxglove_proto as fp
    from stack.messages import topics as tp
    from stack.recording.profiles import bus_decoder

    out = []
    for name, (topic, msg) in _messages(beams, SEED).items():
        js = tp.encode(msg, topic)
        pb = fp.encode_proto(msg)
        schema = fp.proto_schema(topic.schema_name)
        decoder = fp.ProtoDecoder(topic.schema_name, schema.data)
        to_bus = bus_decoder(schema.name, schema.encoding, schema.data, "protobuf")
        assert to_bus is not None and to_bus(pb) == js  # the round trip is exact
        out.append({
            "message": name, "json_bytes": len(js), "protobuf_bytes": len(pb),
            "encode_json_us": _time_us(msg.model_dump_json, repeats),
            "encode_protobuf_us": _time_us(partial(fp.encode_proto, msg, b""), repeats),
            "decode_json_us": _time_us(partial(tp.decode, topic, js), repeats),
            "decode_protobuf_us": _time_us(partial(decoder.message, pb), repeats),
            "transcode_us": _time_us(partial(_transcode, topic, js), repeats),
            "to_bus_us": _time_us(partial(to_bus, pb), repeats),
        })
    return out


# --- 2. the engine -----------------------------------------------------------------------------


def _samples(topic: Any, msg: Any, n: int, key: str) -> list[Any]:
    """``n`` samples of ``msg``'s kind, each different (seeded): a scan's ranges and
    no-return beams, a log's text, so that compression sees no repeated payloads."""
    from stack.messages import foxglove as fg
    from stack.messages import topics as tp
    from stack.recording.recorder import ReceivedSample

    rng = np.random.default_rng(SEED + 1)
    t0 = time.time_ns()
    letters = np.frombuffer(b"abcdefghijklmnopqrstuvwxyz     ", dtype=np.uint8)
    out = []
    for i in range(n):
        stamp = fg.Time.from_ns(t0 + i * 50_000)
        if isinstance(msg, fg.LaserScan):
            ranges = rng.uniform(0.2, 12.0, len(msg.ranges))
            ranges[rng.random(len(msg.ranges)) < 0.3] = math.inf
            m: Any = msg.model_copy(update={"timestamp": stamp, "ranges": tuple(ranges.tolist())})
        else:
            text = rng.choice(letters, len(msg.message)).tobytes().decode()
            m = msg.model_copy(update={"timestamp": stamp, "message": text})
        out.append(ReceivedSample(key, tp.encode(m, topic), topic.encoding, t0 + i * 50_000))
    return out


def engine(profile: str, samples: Sequence[Any], out: Path, batch: int = 1000
           ) -> dict[str, Any]:
    """CPU seconds and file bytes for the engine to write ``samples`` in ``profile``."""
    from stack.recording.recorder import Recorder
    from stack.recording.writer import McapRecorder

    writer = McapRecorder(out, overwrite=True)
    rec = Recorder(writer, profile=profile)
    cpu0, t0 = time.process_time(), time.perf_counter()
    for i in range(0, len(samples), batch):
        rec.record_batch(samples[i:i + batch])
    report_ = rec.finish()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
    return {"profile": profile, "messages": report_.written, "invalid": report_.invalid,
            "cpu_s": cpu, "wall_s": wall, "msg_per_cpu_s": report_.written / max(cpu, 1e-9),
            "file_bytes": out.stat().st_size,
            "bytes_per_msg": out.stat().st_size / max(1, report_.written)}


def engine_phase(beams: int, n_logs: int, n_scans: int, tmp: Path) -> list[dict[str, Any]]:
    msgs = _messages(beams, SEED)
    loads = {"Log (1 KiB)": _samples(*msgs["Log (1 KiB)"], n_logs, "antfield/bench/log"),
             f"LaserScan ({beams} beams)": _samples(*msgs[f"LaserScan ({beams} beams)"],
                                                    n_scans, "antfield/bench/scan")}
    out = []
    for load, samples in loads.items():
        for profile in PROFILES:
            r = engine(profile, samples, tmp / f"engine-{profile}.mcap")
            out.append({"workload": load, **r})
    return out


# --- 3. live -----------------------------------------------------------------------------------


def live(profile: str, rate: int, seconds: float, payloads: list[bytes], out: Path
         ) -> dict[str, Any]:
    """The recorder process fed ``rate`` msg/s of ``payloads`` on loopback Zenoh."""
    key = rec_bench.KEY
    port = rec_bench._port()
    argv = [sys.executable, "-m", "stack.nodes.recorder", "-o", str(out), "--overwrite",
            "--listen", f"tcp/127.0.0.1:{port}", "--cfg", "connect/endpoints:[]",
            "--status-period", "0.2", "--topics", key, "--json", "--profile", profile]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    lines = rec_bench._lines(proc)
    try:
        ready = lines.get(timeout=30)
        if not ready.startswith("antfield-recorder ready"):
            raise RuntimeError(f"recorder did not start: {ready}")
        with rec_bench._bus(port) as bus:
            status = bus.subscribe_raw("antfield/default/node/status")
            rec_bench._matched(bus)
            cpu0 = rec_bench._cpu_s(proc.pid)
            t0 = time.perf_counter()
            sent, achieved = rec_bench._publish(bus, rate, seconds, payloads)
            deadline = time.monotonic() + 20  # until the recorder has written what it got
            written = 0
            while written < sent and time.monotonic() < deadline:
                raw = status.get(timeout=0.2)
                if raw is not None:
                    written = json.loads(raw.payload)["counters"].get(f"written:{key}", 0)
            busy_s = time.perf_counter() - t0
            cpu_s = rec_bench._cpu_s(proc.pid) - cpu0
        os.kill(proc.pid, signal.SIGINT)
        proc.wait(60)
        final: dict[str, Any] = {}
        while not lines.empty():
            line = lines.get()
            if line.startswith("{"):
                final = json.loads(line)
        from stack.recording import inspect

        info = inspect(out)
        in_file = next((t.message_count for t in info.topics if t.topic == key), 0)
        topic = final.get("topics", {}).get(key, {})
        return {"profile": profile, "rate": rate, "sent": sent, "publish_rate": achieved,
                "in_file": in_file, "dropped": topic.get("dropped", 0)
                + final.get("bus_dropped", 0), "invalid": topic.get("invalid", 0),
                "cpu_percent": 100.0 * cpu_s / busy_s, "file_bytes": info.size_bytes,
                "complete": info.complete}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


# --- 4. the demo -------------------------------------------------------------------------------


def demo_phase(tmp: Path, source: Path | None = None) -> dict[str, Any]:
    """The demo's bus messages (recorded now, or read from ``source``) written again by
    the engine in each profile."""
    from stack.messages.topics import TOPICS, split_key
    from stack.recording import iter_messages
    from stack.recording.recorder import ReceivedSample

    src = source or tmp / "demo.mcap"
    stderr, code = "", 0
    if source is None:
        argv = [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo.yaml",
                "speed:=8", "planner:=astar", "--port", str(rec_bench._port()), "--record",
                str(src), "--out", str(tmp / "demo-out"), "--timeout", "8", "--json",
                "--quiet"]
        done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120,
                              check=False)
        stderr, code = done.stderr, done.returncode
        if not src.exists():
            raise RuntimeError(f"the demo wrote no recording (exit {code}): {stderr[-1500:]}")
    samples = []
    for m in iter_messages(src):
        topic = TOPICS.get(split_key(m.topic)[1])
        if topic is not None and m.topic.rsplit("/", 1)[-1] != "rejected":
            samples.append(ReceivedSample(m.topic, m.data, topic.encoding, m.log_time_ns))
    if len(samples) < 500:
        raise RuntimeError(f"the demo recorded only {len(samples)} messages (exit "
                           f"{code}): {stderr[-1500:]}")
    start = min(s.received_ns for s in samples)
    end = max(s.received_ns for s in samples)
    out: dict[str, Any] = {"messages": len(samples), "seconds": (end - start) / 1e9,
                           "recorded_bytes": src.stat().st_size}
    for profile in PROFILES:
        out[profile] = engine(profile, samples, tmp / f"demo-{profile}.mcap", batch=50)
    return out


# --- the command -------------------------------------------------------------------------------


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "record-format",
        help="recording format costs: JSON vs foxglove-sdk protobuf per message, engine, live",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--beams", type=int, default=360, help="beams per scan (default 360)")
    p.add_argument("--repeats", type=int, default=5, help="timing runs per figure (default 5)")
    p.add_argument("--rates", default="20000,40000",
                   help="live phase rates, msg/s, comma-separated (default 20000,40000)")
    p.add_argument("--seconds", type=float, default=10.0,
                   help="seconds per live phase (default 10)")
    p.add_argument("--no-demo", action="store_true", help="skip the demo phase")
    p.add_argument("--demo-mcap", type=Path, metavar="FILE",
                   help="size this recording's messages in the demo phase instead of "
                   "recording the demo")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "record-format")
    p.set_defaults(func=run)


def _rates(text: str) -> list[int]:
    try:
        rates = [int(r) for r in text.split(",") if r.strip()]
    except ValueError:
        rates = []
    if not rates or any(r <= 0 for r in rates):
        from stack.errors import ConfigError

        raise ConfigError(f"--rates {text!r}: expected positive integers, e.g. 20000,40000")
    return rates


def run(args: argparse.Namespace) -> int:
    rates = _rates(args.rates)
    if args.beams < 1 or args.repeats < 1 or args.seconds <= 0:
        from stack.errors import ConfigError

        raise ConfigError("--beams and --repeats must be >= 1 and --seconds > 0")
    result: dict[str, Any] = {"beams": args.beams, "seed": SEED,
                              "load_1min_before": os.getloadavg()[0]}
    steal = StealMeter()
    result["per_message"] = per_message(args.beams, args.repeats)
    with tempfile.TemporaryDirectory(prefix="antfield-bench-") as name:
        tmp = Path(name)
        result["engine"] = engine_phase(args.beams, 50_000, 5_000, tmp)
        payloads = [rec_bench._payload(1024, i) for i in range(16)]
        result["live"] = [live(profile, rate, args.seconds, payloads, tmp / "live.mcap")
                          for rate in rates for profile in PROFILES]
        result["demo"] = None if args.no_demo else demo_phase(tmp, args.demo_mcap)
    result["load_1min_after"] = os.getloadavg()[0]
    result["steal_percent"] = steal.percent
    if args.json:
        print(json.dumps(result, separators=(",", ":")))
    body = _body(args, result)
    if not args.json:
        print(body)
    report.write(args, body, seeds=f"{SEED} (numpy default_rng: ranges, no-return beams, "
                 "path and obstacles); the demo with the launch file's seed 0.")
    return 0


def _body(args: argparse.Namespace, result: dict[str, Any]) -> str:
    t1 = report.Table(["message", "JSON B", "protobuf B", "encode JSON us",
                       "encode protobuf us", "decode JSON us", "decode protobuf us",
                       "JSON -> protobuf us", "protobuf -> JSON us"],
                      [-1, 1, 1, 1, 1, 1, 1, 1, 1])
    for r in result["per_message"]:
        t1.add(r["message"], r["json_bytes"], r["protobuf_bytes"],
               f"{r['encode_json_us']:.1f}", f"{r['encode_protobuf_us']:.1f}",
               f"{r['decode_json_us']:.1f}", f"{r['decode_protobuf_us']:.1f}",
               f"{r['transcode_us']:.1f}", f"{r['to_bus_us']:.1f}")
    t2 = report.Table(["workload", "profile", "messages", "msg per CPU s", "B per msg in file"],
                      [-1, -1, 1, 1, 1])
    for r in result["engine"]:
        t2.add(r["workload"], r["profile"], r["messages"], f"{r['msg_per_cpu_s']:.0f}",
               f"{r['bytes_per_msg']:.0f}")
    t3 = report.Table(["profile", "rate msg/s", "sent", "publish msg/s", "in file", "dropped",
                       "recorder CPU %", "file MB"], [-1, 1, 1, 1, 1, 1, 1, 1])
    for r in result["live"]:
        t3.add(r["profile"], r["rate"], r["sent"], f"{r['publish_rate']:.0f}", r["in_file"],
               r["dropped"], f"{r['cpu_percent']:.0f}", f"{r['file_bytes'] / 1e6:.1f}")
    parts = [
        f"Load (1-minute average) {result['load_1min_before']:.1f} before and "
        f"{result['load_1min_after']:.1f} after, on {os.cpu_count()} cores; "
        f"{result['steal_percent']:.1f}% of the CPU time stolen by the host meanwhile. "
        "Other work on the machine slows every figure alike; compare within a table.", "",
        f"Per message (median of {args.repeats} runs; the scan has {args.beams} beams, about "
        "30% without a return):", "", t1.markdown(), "",
        "The recording engine alone, batches of 1,000 samples (zstd):", "", t2.markdown(), "",
        f"Live, recorder process on loopback Zenoh, 1 KiB foxglove.Log for {args.seconds:g} s "
        "per row (the publisher shares the 2 cores):", "", t3.markdown(),
    ]
    demo = result["demo"]
    if demo is not None:
        t4 = report.Table(["profile", "file KiB", "engine CPU s"], [-1, 1, 1])
        for profile in PROFILES:
            d = demo[profile]
            t4.add(profile, f"{d['file_bytes'] / 1024:.0f}", f"{d['cpu_s']:.2f}")
        what = (f"`{args.demo_mcap}`" if args.demo_mcap is not None else
                "The demo (8 wall seconds at 8x)")
        parts += ["", f"{what}: {demo['messages']} bus messages over {demo['seconds']:.1f} s, "
                  "written again by the engine in each profile (batches of 50):", "",
                  t4.markdown()]
    return "\n".join(parts)
