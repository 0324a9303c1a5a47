"""``antfield bench soak``: missions in a loop through the whole process graph, recorded.

One graph of the demo launch file (``scenarios/launch/demo.yaml``: sensor simulator,
rover, planner, controller, and the recorder of its ``record:`` section) runs for
``--minutes`` of wall time, started as ``antfield launch`` starts it (hub session on a
free ``tcp/127.0.0.1`` port, the recorder first, the prefork template, the supervisor),
with one difference: the sensor simulator does not publish the scenario's goal; the bench
does, and as soon as a mission ends (reached, failed, or ``--mission-timeout-s`` of wall
time) it sends the next one, back and forth between the scenario's goal and start. So the
same processes drive mission after mission, and a leak in any of them grows.

Every ``--sample-s`` it reads, for each process of the graph (the nodes, the recorder,
the prefork template and this launcher), the resident set (``VmRSS`` in
``/proc/PID/status``) and the open file descriptors (``/proc/PID/fd``). Verdicts:

- RSS: the median of the last tenth of the samples after the warm-up against the median
  of the first tenth after it grows by less than 10% (warm-up: the first mission and at
  least the first tenth of the run);
- descriptors: the same medians, no growth at all;
- nothing lost: every message this launcher's own subscription counted per topic is in
  the recording (MCAP summary statistics), and the recorder reports nothing dropped.

The soak runs at normal scheduling priority (``controller_priority:=0
sim_priority:=0``; ``--arg`` overrides any launch argument). The recording goes to a
temporary folder that is removed afterwards unless ``--keep DIR``. Every process it
starts it stops, by PID (the supervisor signals each node's own process group).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from tools.bench import _report as report

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios" / "launch" / "demo.yaml"
RSS_GROWTH_GOAL = 0.10
"""Largest RSS growth after the warm-up that passes (a fraction)."""


# --- sampling /proc ----------------------------------------------------------------------


def rss_kib(pid: int) -> int | None:
    """Resident set of a process in KiB (``VmRSS``), None if it is gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def open_fds(pid: int) -> int | None:
    """Open file descriptors of a process, None if it is gone or unreadable."""
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


@dataclass
class Series:
    """One process's samples: (wall seconds since the start, RSS KiB, fds), and its PIDs."""

    name: str
    samples: list[tuple[float, int, int]] = field(default_factory=list)
    pids: list[int] = field(default_factory=list)


class Sampler:
    """Samples RSS and descriptors of the processes ``pids()`` names, every ``period_s``."""

    def __init__(self, pids: Callable[[], Mapping[str, int | None]], period_s: float,
                 t0: float) -> None:
        self._pids = pids
        self.period_s = period_s
        self._t0 = t0
        self.series: dict[str, Series] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="soak-sampler", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def sample(self) -> None:
        t = time.monotonic() - self._t0
        for name, pid in self._pids().items():
            if pid is None:
                continue
            rss, fds = rss_kib(pid), open_fds(pid)
            if rss is None or fds is None:
                continue
            s = self.series.setdefault(name, Series(name))
            if not s.pids or s.pids[-1] != pid:
                s.pids.append(pid)
            s.samples.append((t, rss, fds))

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


# --- missions ----------------------------------------------------------------------------


@dataclass
class Mission:
    goal_id: int
    target: str
    outcome: str
    reason: str
    wall_s: float
    sim_s: float | None
    paths: int


class Missions:
    """Sends goals on the graph's bus and waits for each mission's outcome."""

    def __init__(self, bus: Any, targets: list[tuple[str, tuple[float, float]]],
                 tolerance_m: float, timeout_s: float) -> None:
        self.bus = bus
        self.targets = targets
        self.tolerance_m = tolerance_m
        self.timeout_s = timeout_s
        self.done: list[Mission] = []
        self._cond = threading.Condition()
        self._status: Any = None
        self._sim_ns = 0
        self._paths: set[tuple[int, int]] = set()
        bus.subscribe("mission/status", self._on_status)
        bus.subscribe("clock", self._on_clock)
        bus.subscribe("path", self._on_path)

    def _on_status(self, sample: Any) -> None:
        with self._cond:
            self._status = sample.msg
            self._cond.notify_all()

    def _on_clock(self, sample: Any) -> None:
        self._sim_ns = int(sample.msg.sim_time_ns)

    def _on_path(self, sample: Any) -> None:
        self._paths.add((int(sample.msg.goal_id), int(sample.msg.plan_id)))

    def run(self, until: float, stop: threading.Event,
            say: Callable[[str], None], max_missions: int = 0) -> None:
        """Missions until the monotonic time ``until`` (the last one may run past it, up
        to its timeout), ``max_missions`` (0: no limit) or ``stop``."""
        from stack.messages.convert import goal_from

        goal_id = 0
        while time.monotonic() < until and not stop.is_set():
            if max_missions and goal_id >= max_missions:
                break
            goal_id += 1
            name, xy = self.targets[(goal_id - 1) % len(self.targets)]
            t0, sim0 = time.monotonic(), self._sim_ns
            self.bus.publish("goal", goal_from(xy, self._sim_ns, tolerance_m=self.tolerance_m,
                                               goal_id=goal_id))
            deadline = t0 + self.timeout_s
            outcome, reason, sim_s = "timeout", f"no outcome within {self.timeout_s:g} s", None
            with self._cond:
                while not stop.is_set():
                    s = self._status
                    if s is not None and s.goal_id == goal_id and s.outcome is not None:
                        outcome, reason = str(s.outcome), str(s.reason)
                        sim_s = (self._sim_ns - sim0) / 1e9
                        break
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(min(left, 0.5))
            if stop.is_set():
                outcome, reason = "stopped", "the soak was stopped"
            m = Mission(goal_id, name, outcome, reason, time.monotonic() - t0, sim_s,
                        sum(1 for g, _ in self._paths if g == goal_id))
            self.done.append(m)
            sim = f"{m.sim_s:6.1f}" if m.sim_s is not None else "     -"
            say(f"mission {m.goal_id:3d} to {m.target:<5} {m.outcome:<8} wall {m.wall_s:6.1f} s "
                f"sim {sim} s  paths {m.paths}  {m.reason}".rstrip())


# --- the graph ---------------------------------------------------------------------------


class Counts:
    """Messages per topic on the graph's keys, from one raw subscription. (Not the
    launcher's RunMonitor: it keeps every odometry pose of the run, the driven track,
    which over a soak is a growth of its own, about 1.3 MiB a minute.)"""

    def __init__(self, bus: Any, namespace: str) -> None:
        self.counts: dict[str, int] = {}
        self._sub = bus.subscribe_raw(f"antfield/{namespace}/**", self._on_raw,
                                      queue_size=65536)

    def _on_raw(self, raw: Any) -> None:
        from stack.errors import TransportError
        from stack.messages.topics import split_key

        try:
            name = split_key(raw.key)[1]
        except TransportError:
            name = raw.key
        self.counts[name] = self.counts.get(name, 0) + 1


def _scenario_targets(path: str) -> tuple[list[tuple[str, tuple[float, float]]], float]:
    from stack.maps.scenario import load_scenario

    sc = load_scenario(path)
    tol = sc.spec.sim.goal_tolerance_m if sc.spec is not None else 0.5
    goal = sc.grid.centre(sc.goal)
    start = sc.grid.centre(sc.start)
    return [("goal", (float(goal[0]), float(goal[1]))),
            ("start", (float(start[0]), float(start[1])))], float(tol)


def _recorded(files: list[str]) -> tuple[dict[str, int], dict[str, dict[str, int]]]:
    """Messages per topic in the files (summary statistics, else a scan), and the
    recorder's own counters (``antfield.stats``) summed over the files."""
    from mcap.reader import make_reader

    from stack.recording.reader import read_stats

    counts: dict[str, int] = {}
    own: dict[str, dict[str, int]] = {}
    for f in files:
        with open(f, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            if summary is not None and summary.statistics is not None:
                for cid, n in summary.statistics.channel_message_counts.items():
                    topic = summary.channels[cid].topic
                    counts[topic] = counts.get(topic, 0) + n
            else:
                for _schema, channel, _msg in reader.iter_messages():
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
        for topic, values in read_stats(f).items():
            acc = own.setdefault(topic, {})
            for k, v in values.items():
                acc[k] = acc.get(k, 0) + v
    return counts, own


def run_soak(args: argparse.Namespace, say: Callable[[str], None]) -> dict[str, Any]:
    """Start the graph, loop missions for ``args.minutes``, stop it; the raw results."""
    from stack.launch.graph import plan_graph, process_specs
    from stack.launch.prefork import Prefork
    from stack.launch.recorder_process import GraphRecorder
    from stack.launch.run import node_modules, reserve_port
    from stack.launch.spec import RecordSpec, load_launch, parse_overrides
    from stack.launch.supervisor import Event, Supervisor
    from stack.transport.config import TransportConfig
    from stack.transport.zenoh_bus import ZenohBus

    overrides: dict[str, Any] = {"controller_priority": "0", "sim_priority": "0",
                                 "scenario": str(ROOT / "scenarios" / "dynamic.yaml")}
    overrides.update(parse_overrides(list(args.arg)))
    launch = load_launch(args.launch, overrides)
    spec = launch.spec
    sims = [n for n in spec.nodes if n.type == "sensor_sim"]
    if len(sims) != 1:
        raise SystemExit(f"antfield bench soak: {args.launch} has {len(sims)} sensor_sim "
                         "nodes; the soak sends the goals of its one scenario")
    scenario = str(sims[0].params["scenario"])
    targets, tolerance = _scenario_targets(scenario)
    nodes = [n.model_copy(update={"params": {**n.params, "publish_goal": False}})
             if n.type == "sensor_sim" else n for n in spec.nodes]
    record = spec.record or RecordSpec()
    record_dir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="antfield-soak-"))
    record_dir.mkdir(parents=True, exist_ok=True)
    record = record.model_copy(update={"enabled": True,
                                       "path": str(record_dir / "soak-{time}.mcap")})
    launch = launch.model_copy(update={"spec": spec.model_copy(
        update={"nodes": nodes, "record": record})})
    ns = launch.spec.namespace

    reserved = reserve_port(0)
    hub = f"tcp/127.0.0.1:{int(reserved.getsockname()[1])}"
    transport = ["--connect", hub]
    recorder = GraphRecorder(launch, record, transport, None)
    prefork: Prefork | None = None
    bus: ZenohBus | None = None
    events: list[Event] = []
    t_start = time.monotonic()
    try:
        planned = plan_graph(launch)
        reserved.close()
        prefork = Prefork(node_modules(launch), fork=threading.active_count() == 1)
        bus = ZenohBus(TransportConfig(listen=(hub,), connect=()), namespace=ns)
        recorder.wait_ready(15.0)
        monitor = Counts(bus, ns)
        missions = Missions(bus, targets, tolerance, args.mission_timeout_s)
        specs = process_specs(launch, planned, [*transport, "--wait-for-recorder", "2"])
        devnull: IO[str] = open(os.devnull, "w")  # noqa: SIM115
        sup = Supervisor(specs, on_event=events.append, out=devnull, prefork=prefork)
        live_prefork = prefork

        def pids() -> dict[str, int | None]:
            out: dict[str, int | None] = dict(sup.pids())
            rec = recorder.current.proc
            out["recorder"] = rec.pid if rec.poll() is None else None
            out["prefork"] = live_prefork.pid if live_prefork.alive else None
            out["launcher"] = os.getpid()
            return out

        sampler = Sampler(pids, args.sample_s, t_start)
        stop = threading.Event()
        live_bus = bus

        def drive() -> None:
            try:
                # the graph is up once the map is latched and the first status arrived
                deadline = time.monotonic() + 60.0
                while time.monotonic() < deadline and not stop.is_set():
                    if monitor.counts.get("map") and monitor.counts.get("mission/status"):
                        break
                    stop.wait(0.1)
                sampler.sample()
                missions.run(t_start + args.minutes * 60.0, stop, say, args.max_missions)
            finally:
                sup.request_stop("soak over", "soak")

        previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

        def on_signal(signum: int, frame: Any) -> None:
            stop.set()
            sup.request_stop(f"stopped by {signal.Signals(signum).name}", "signal")

        for s in previous:
            signal.signal(s, on_signal)
        sampler.start()
        driver = threading.Thread(target=drive, name="soak-missions", daemon=True)
        driver.start()
        try:
            outcome = sup.run()
        finally:
            stop.set()
            for s, h in previous.items():
                signal.signal(s, h)
            sampler.stop()
            driver.join(10.0)
            devnull.close()
        published = dict(monitor.counts)
        # what this launcher's own subscriptions dropped or missed (its counts undercount)
        launcher_lost = {name: c.get("dropped", 0) for name, c in live_bus.stats.snapshot().items()
                         if c.get("dropped")}
        launcher_lost.update({f"missed:{k}": n for k, n in live_bus.missed().items()})
    finally:
        if prefork is not None:
            prefork.close()
        recorder.stop()
        if bus is not None:
            bus.close()
    summary = recorder.summary()
    recorded, own = _recorded([f for f in summary.files if Path(f).exists()])
    result = {
        "launch": str(args.launch), "launch_args": dict(launch.args), "scenario": scenario,
        "namespace": ns,
        "minutes": args.minutes, "sample_s": args.sample_s,
        "wall_s": time.monotonic() - t_start, "stopped": outcome.reason,
        "restarts": dict(outcome.restarts),
        "missions": [m.__dict__ for m in missions.done],
        "series": {name: {"pids": s.pids, "samples": s.samples}
                   for name, s in sampler.series.items()},
        "published": published, "recorded": recorded, "recorder_stats": own,
        "launcher_lost": launcher_lost,
        "recording": summary.as_dict(), "record_dir": str(record_dir),
    }
    if not args.keep:
        shutil.rmtree(record_dir, ignore_errors=True)
    return result


# --- verdicts ----------------------------------------------------------------------------


def _window(samples: list[tuple[float, int, int]], warm_s: float) -> tuple[list[Any], list[Any]]:
    after = [s for s in samples if s[0] >= warm_s] or samples[-1:]
    n = max(1, len(after) // 10)
    return after[:n], after[-n:]


def analyse(r: dict[str, Any]) -> dict[str, Any]:
    """Per-process growth, messages lost, mission outcomes and the verdicts."""
    missions = r["missions"]
    first_end = missions[0]["wall_s"] if missions else 0.0
    samples_t = [s[0] for v in r["series"].values() for s in v["samples"]]
    t_first = min(samples_t) if samples_t else 0.0
    span = (max(samples_t) - t_first) if samples_t else 0.0
    # warm-up: the first mission (from the first sample) and at least a tenth of the run
    warm_s = t_first + max(first_end, span / 10)
    procs: dict[str, dict[str, Any]] = {}
    for name, v in sorted(r["series"].items()):
        samples = [tuple(s) for s in v["samples"]]
        if not samples:
            continue
        base, last = _window(samples, warm_s)
        rss0 = statistics.median(s[1] for s in base)
        rss1 = statistics.median(s[1] for s in last)
        fd0 = statistics.median(s[2] for s in base)
        fd1 = statistics.median(s[2] for s in last)
        procs[name] = {
            "pids": v["pids"], "samples": len(samples),
            "rss_first_mib": samples[0][1] / 1024,
            "rss_peak_mib": max(s[1] for s in samples) / 1024,
            "rss_base_mib": rss0 / 1024, "rss_final_mib": rss1 / 1024,
            "rss_growth": (rss1 - rss0) / rss0 if rss0 else 0.0,
            "fds_base": fd0, "fds_final": fd1, "fds_max": max(s[2] for s in samples),
            "fd_growth": fd1 - fd0,
        }
    ns = r["namespace"]
    topics: dict[str, dict[str, int]] = {}
    for name, n in sorted(r["published"].items()):
        key = f"antfield/{ns}/{name}"
        got = int(r["recorded"].get(key, 0))
        topics[name] = {"published": n, "recorded": got, "lost": max(0, n - got)}
    own_dropped = sum(int(v.get("dropped", 0)) for v in r["recorder_stats"].values())
    lost = sum(t["lost"] for t in topics.values())
    outcomes: dict[str, int] = {}
    for m in missions:
        outcomes[m["outcome"]] = outcomes.get(m["outcome"], 0) + 1
    worst_rss = max((p["rss_growth"] for p in procs.values()), default=0.0)
    worst_fd = max((p["fd_growth"] for p in procs.values()), default=0.0)
    restarted = {k: len(p["pids"]) - 1 for k, p in procs.items() if len(p["pids"]) > 1}
    verdicts = [
        {"what": f"RSS growth after warm-up < {RSS_GROWTH_GOAL:.0%} (every process)",
         "value": f"{worst_rss:+.1%} worst", "pass": worst_rss < RSS_GROWTH_GOAL},
        {"what": "no descriptor growth (every process)",
         "value": f"{worst_fd:+g} worst", "pass": worst_fd <= 0},
        {"what": "nothing lost (published = recorded, recorder dropped 0)",
         "value": f"{lost} lost, {own_dropped} dropped",
         "pass": lost == 0 and own_dropped == 0 and not r["recording"]["failed"]},
        {"what": "every process kept its PID (no restarts)",
         "value": ", ".join(f"{k} {n}" for k, n in restarted.items()) or "none",
         "pass": not restarted},
    ]
    return {"warmup_s": warm_s, "processes": procs, "topics": topics,
            "messages_published": sum(t["published"] for t in topics.values()),
            "messages_recorded": sum(t["recorded"] for t in topics.values()),
            "messages_lost": lost, "recorder_dropped": own_dropped, "outcomes": outcomes,
            "verdicts": verdicts, "pass": all(v["pass"] for v in verdicts)}


# --- printing ----------------------------------------------------------------------------


def _over_time(r: dict[str, Any], rows: int) -> report.Table:
    names = sorted(r["series"])
    table = report.Table(["t min", *(f"{n} MiB/fds" for n in names)],
                         [6, *([max(12, len(n) + 8) for n in names])])
    times = sorted({s[0] for v in r["series"].values() for s in v["samples"]})
    if not times:
        return table
    n = min(rows, len(times))
    picked = sorted({times[round(i * (len(times) - 1) / max(1, n - 1))] for i in range(n)})
    for t in picked:
        cells = []
        for n in names:
            near = [s for s in r["series"][n]["samples"] if abs(s[0] - t) < 1e-9]
            cells.append(f"{near[0][1] / 1024:.1f}/{near[0][2]}" if near else "-")
        table.add(f"{t / 60:.1f}", *cells)
    return table


def tables(r: dict[str, Any], a: dict[str, Any], rows: int) -> list[tuple[str, report.Table]]:
    procs = report.Table(["process", "PIDs", "RSS start", "RSS base", "RSS final", "growth",
                          "fds base", "fds final", "fds max"], [-12, 5, 10, 9, 10, 8, 9, 10, 8])
    for name, p in a["processes"].items():
        procs.add(name, len(p["pids"]), f"{p['rss_first_mib']:.1f}", f"{p['rss_base_mib']:.1f}",
                  f"{p['rss_final_mib']:.1f}", f"{p['rss_growth']:+.1%}", f"{p['fds_base']:g}",
                  f"{p['fds_final']:g}", p["fds_max"])
    msgs = report.Table(["topic", "published", "recorded", "lost"], [-16, 10, 10, 6])
    for name, t in a["topics"].items():
        msgs.add(name, t["published"], t["recorded"], t["lost"])
    msgs.add("total", a["messages_published"], a["messages_recorded"], a["messages_lost"])
    missions = report.Table(["outcome", "missions", "wall s median", "wall s max", "sim s median"],
                            [-10, 9, 14, 11, 13])
    for outcome in sorted(a["outcomes"]):
        ms = [m for m in r["missions"] if m["outcome"] == outcome]
        sims = [m["sim_s"] for m in ms if m["sim_s"] is not None]
        missions.add(outcome, len(ms), f"{statistics.median(m['wall_s'] for m in ms):.1f}",
                     f"{max(m['wall_s'] for m in ms):.1f}",
                     f"{statistics.median(sims):.1f}" if sims else "-")
    verdicts = report.Table(["verdict", "value", "result"], [-56, -24, -6])
    for v in a["verdicts"]:
        verdicts.add(v["what"], v["value"], "PASS" if v["pass"] else "FAIL")
    return [("RSS (MiB) and open descriptors over time", _over_time(r, rows)),
            ("Per process, after the warm-up", procs), ("Messages", msgs),
            ("Missions", missions), ("Verdicts", verdicts)]


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "soak",
        help="missions in a loop through the recorded graph: RSS, descriptors, messages lost",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--minutes", type=float, default=30.0,
                   help="wall minutes of missions (default 30); the last mission finishes")
    p.add_argument("--launch", type=Path, default=DEMO, help="launch file (the demo)")
    p.add_argument("--arg", action="append", default=[], metavar="NAME:=VALUE",
                   help="launch argument (repeatable), e.g. speed:=8")
    p.add_argument("--sample-s", type=float, default=5.0,
                   help="seconds between /proc samples (default 5)")
    p.add_argument("--mission-timeout-s", type=float, default=180.0,
                   help="wall seconds after which a mission counts as timed out (180)")
    p.add_argument("--max-missions", type=int, default=0,
                   help="stop after this many missions (0: as many as fit)")
    p.add_argument("--rows", type=int, default=13, help="rows of the over-time table (13)")
    p.add_argument("--keep", metavar="DIR", help="keep the recording in DIR")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "soak")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from stack.errors import ConfigError

    command = report.command_line(args)
    if not args.minutes > 0 or not args.sample_s > 0 or not args.mission_timeout_s > 0:
        raise ConfigError("--minutes, --sample-s and --mission-timeout-s must be > 0")
    if args.max_missions < 0 or args.rows < 2:
        raise ConfigError("--max-missions must be >= 0 and --rows >= 2")
    say: Callable[[str], None] = (lambda line: print(line, file=sys.stderr, flush=True)) \
        if args.json else (lambda line: print(line, flush=True))
    r = run_soak(args, say)
    a = analyse(r)
    r["analysis"] = a
    shown = tables(r, a, args.rows)
    notes = [
        f"{len(r['missions'])} missions in {r['wall_s'] / 60:.1f} min of wall time, back and "
        f"forth between the goal and the start of `{Path(r['scenario']).name}`; warm-up "
        f"{a['warmup_s']:.0f} s; {sum(len(v['samples']) for v in r['series'].values())} "
        f"samples every {r['sample_s']:g} s; stopped: {r['stopped']}",
        "published: what the launcher's own subscription counted per topic; recorded: the "
        "recording's MCAP statistics; the recorder's own dropped counter beside them",
    ]
    if args.json:
        print(json.dumps(r, default=str))
    else:
        for title, table in shown:
            print(f"\n{title}\n{table.text()}")
        print("\n" + "\n".join(notes))
        print("PASS" if a["pass"] else "FAIL")
    body = "\n\n".join(f"### {title}\n\n{table.markdown()}" for title, table in shown)
    body += "\n\n" + "\n".join(f"- {n}" for n in notes)
    seed = r["launch_args"].get("seed")
    report.write(args, body, command=command,
                 seeds=f"seed {seed} (the launch file's `seed` argument: planner, world and "
                 f"LiDAR); the same every mission")
    return 0 if a["pass"] else 1
