"""``antfield bench fuzz``: property-based fuzzing of every file reader and message decoder.

Targets (``tools/bench/_fuzz_targets.py``): the MovingAI ``.map`` and ``.scen`` readers,
the ROS ``map.yaml`` and its image, scenario YAML, launch YAML with the graph check,
MCAP as ``antfield info`` reads it and as ``antfield replay`` / ``cat`` read it, and
``decode`` of every topic of the registry. Each gets ``--cases`` inputs from hypothesis
(seeded with ``--seed``, no example database; a third arbitrary bytes, a third byte
mutations of valid files, a third structural mutations of their parsed documents).

The property, per case: the reader returns, or raises one of the project's typed errors
(``AntfieldError``; ``MessageError`` for the decoders), within ``--case-timeout-s`` of CPU
time. Anything else is a failure, printed with its traceback's last frame and the input.
Per target it prints the cases, the distinct errors raised (by type and message with the
numbers taken out), the slowest case, the largest Python allocation of one case
(tracemalloc, on every tenth case: tracing slows the readers three- to fourfold) and
the process's peak RSS meanwhile (``VmHWM``, reset per target),
and the median time per case against the baseline measured in the same run: the reader on
its valid input.

Map files are held to ``ANTFIELD_MAX_MAP_CELLS`` = ``--max-map-cells`` (default 262,144,
512 x 512) while fuzzing: the limit is what makes a large map cost bounded, and under the
shipped limit one case could legitimately allocate gigabytes.
"""

from __future__ import annotations

import argparse
import atexit
import json
import multiprocessing
import os
import re
import shutil
import signal
import statistics
import sys
import tempfile
import time
import traceback
import tracemalloc
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from tools.bench import _report as report

DEFAULT_CASES = 10_000
MAX_MAP_CELLS = 512 * 512


class CaseTimeout(BaseException):
    """A case ran past its CPU time bound (a BaseException: a reader's ``except
    Exception`` must not turn it into a typed error)."""


def _on_prof(signum: int, frame: FrameType | None) -> None:
    raise CaseTimeout


@dataclass
class Failure:
    kind: str
    """``traceback`` (an untyped exception) or ``hang`` (over the time bound)."""
    error: str
    where: str
    input_head: str
    input_len: int


@dataclass
class Result:
    name: str
    what: str
    cases: int = 0
    returned: int = 0
    errors: Counter[str] = field(default_factory=Counter)
    failures: list[Failure] = field(default_factory=list)
    slowest_s: float = 0.0
    slowest_head: str = ""
    total_s: float = 0.0
    times: list[float] = field(default_factory=list)
    """Times of the untraced cases."""
    traced: int = 0
    case_peak_bytes: int = 0
    case_peak_head: str = ""
    cpu_s: float = 0.0
    """CPU time of the whole target: generating the inputs and reading them."""
    inputs: dict[str, bytes] = field(default_factory=dict)
    """The slowest input, the one that allocated most, and the failing ones (``--save``)."""
    peak_rss_kib: int = 0
    baseline_s: float = 0.0


_NUMBERS = re.compile(r"\d+(\.\d+)?(e[-+]?\d+)?")
_QUOTED = re.compile(r"'[^']*'|\"[^\"]*\"")


def error_kind(err: BaseException, scratch: str) -> str:
    """``Type: message`` with the scratch folder, quoted text and numbers taken out: the
    same check failing on different values is one distinct error."""
    text = str(err).replace(scratch, "").splitlines()[0] if str(err) else ""
    text = _NUMBERS.sub("N", _QUOTED.sub("'…'", text))
    return f"{type(err).__name__}: {text[:120]}"


def _where(err: BaseException) -> str:
    frames = traceback.extract_tb(err.__traceback__)
    for fr in reversed(frames):
        if "/site-packages/" not in fr.filename and "/tools/bench/" not in fr.filename:
            return f"{Path(fr.filename).name}:{fr.lineno} in {fr.name}"
    if not frames:
        return "?"
    last = frames[-1]
    return f"{Path(last.filename).name}:{last.lineno} in {last.name}"


def _vm(key: str) -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def _reset_peak_rss() -> None:
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")  # resets VmHWM to the current RSS (Linux >= 4.0)
    except OSError:
        pass


def run_target(target: Any, cases: int, seed: int, timeout_s: float, scratch: str,
               baseline_runs: int = 30, trace_every: int = 10) -> Result:
    """Fuzz one target with ``cases`` hypothesis examples; never raises for a case."""
    from hypothesis import HealthCheck, Phase, Verbosity, given, settings
    from hypothesis import seed as hyp_seed

    res = Result(target.name, target.what)

    def timed(data: bytes) -> tuple[float, BaseException | None]:
        signal.setitimer(signal.ITIMER_PROF, timeout_s)
        t0 = time.perf_counter()
        err: BaseException | None = None
        try:
            target.read(data)
        except CaseTimeout as e:
            err = e
        except Exception as e:
            err = e
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
        return time.perf_counter() - t0, err

    try:
        target.read(target.valid)  # first call untimed: imports, caches
    except Exception as err:
        raise RuntimeError(f"{target.name}: the valid input fails: {err!r}") from err
    # baseline: the reader on its valid input, timed as the untraced cases are
    times = []
    for _ in range(baseline_runs):
        dt, failed = timed(target.valid)
        if failed is not None:
            raise RuntimeError(f"{target.name}: the valid input fails: {failed!r}") from failed
        times.append(dt)
    res.baseline_s = statistics.median(times)

    def batch(inputs: list[bytes]) -> None:
        for data in inputs:
            if res.cases < cases:
                one(data)

    def one(data: bytes) -> None:
        traced = res.cases % trace_every == 0
        if traced:
            tracemalloc.start()
        dt, err = timed(data)
        peak = 0
        if traced:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            res.traced += 1
        else:
            res.times.append(dt)
        res.cases += 1
        res.total_s += dt
        if err is not None and not isinstance(err, target.allowed) and len(res.failures) < 20:
            res.inputs[f"failure-{len(res.failures)}"] = data
        if peak > res.case_peak_bytes:
            res.case_peak_bytes, res.case_peak_head = peak, repr(data[:300])
            res.inputs["peak"] = data
        if dt > res.slowest_s:
            res.slowest_s, res.slowest_head = dt, repr(data[:80])
            res.inputs["slowest"] = data
        if err is None:
            res.returned += 1
        elif isinstance(err, CaseTimeout):
            res.failures.append(Failure("hang", f"over {timeout_s:g} s of CPU", "",
                                        repr(data[:300]), len(data)))
        elif isinstance(err, target.allowed):
            res.errors[error_kind(err, scratch)] += 1
        else:
            res.failures.append(Failure("traceback", f"{type(err).__name__}: {str(err)[:300]}",
                                        _where(err), repr(data[:300]), len(data)))

    _reset_peak_rss()
    cpu0 = time.process_time()
    rounds = 0
    while res.cases < cases:  # one round, unless hypothesis stops short of the examples
        examples = -(-(cases - res.cases) // max(1, target.batch))
        given_batch: Callable[[], None] = given(target.strategy)(batch)  # type: ignore[no-untyped-call]
        test = settings(max_examples=examples, database=None, deadline=None,
                        derandomize=False, phases=[Phase.generate],
                        suppress_health_check=list(HealthCheck), verbosity=Verbosity.quiet,
                        report_multiple_bugs=False)(given_batch)
        before = res.cases
        hyp_seed(seed + rounds)(test)()
        rounds += 1
        if res.cases == before:
            break
    res.cpu_s = time.process_time() - cpu0
    res.peak_rss_kib = _vm("VmHWM")
    return res


_WORKER: dict[str, Any] = {}
"""This process's scratch folder and targets (one set per fuzzing process)."""


def _init_worker(max_map_cells: int, worker: bool = True) -> None:
    """Prepare a process to fuzz: the map limit, the compiled kernels (or numba's cached
    ones, loaded before any case is timed), the CPU timer's handler, the scratch folder.
    A ``worker`` of the pool also ends with the bench (a killed bench left them running)."""
    from stack.launch.prefork import die_with_parent, warm_kernels
    from tools.bench._fuzz_targets import Scratch, file_targets, message_targets

    if worker:
        die_with_parent(signal.SIGKILL)
    os.environ["ANTFIELD_MAX_MAP_CELLS"] = str(max_map_cells)
    warm_kernels()
    _WORKER["previous"] = signal.signal(signal.SIGPROF, _on_prof)
    tmp = tempfile.mkdtemp(prefix="antfield-fuzz-")
    atexit.register(shutil.rmtree, tmp, True)
    _WORKER["tmp"] = tmp
    targets = [*file_targets(Scratch(Path(tmp))), *message_targets()]
    _WORKER["targets"] = {t.name: t for t in targets}


def _fuzz_one(name: str, cases: int, seed: int, timeout_s: float) -> Result:
    return run_target(_WORKER["targets"][name], cases, seed, timeout_s, _WORKER["tmp"] + os.sep)


def run_all(args: argparse.Namespace) -> tuple[list[Result], dict[str, Any]]:
    """Every chosen target, in ``--jobs`` processes (1: this one)."""
    from tools.bench._fuzz_targets import target_names

    names = target_names()
    wanted = [w.strip() for w in args.only.split(",")] if args.only else None
    if wanted:
        names = [n for n in names if any(n.startswith(w) for w in wanted)]
    done: dict[str, Result] = {}

    def show(r: Result) -> None:
        done[r.name] = r
        if not args.json:
            print(_line(r), flush=True)

    if args.jobs == 1:
        _init_worker(args.max_map_cells, worker=False)
        try:
            for name in names:
                show(_fuzz_one(name, args.cases, args.seed, args.case_timeout_s))
        finally:
            signal.signal(signal.SIGPROF, _WORKER.pop("previous"))
    elif names:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(args.jobs, len(names)), mp_context=context,
                                 initializer=_init_worker,
                                 initargs=(args.max_map_cells,)) as pool:
            futures = [pool.submit(_fuzz_one, n, args.cases, args.seed, args.case_timeout_s)
                       for n in names]
            for future in as_completed(futures):
                show(future.result())
    info = {"seed": args.seed, "cases_per_target": args.cases, "jobs": args.jobs,
            "case_timeout_s": args.case_timeout_s, "max_map_cells": args.max_map_cells}
    return [done[n] for n in names], info


# --- the report --------------------------------------------------------------------------

COLUMNS = ["target", "cases", "returned", "typed errors", "distinct", "failures",
           "slowest ms", "p50 us", "mean us", "baseline us", "p50 ratio", "case peak KiB",
           "RSS peak MiB"]
WIDTHS = [-20, 6, 8, 12, 8, 8, 10, 8, 8, 11, 9, 13, 12]


def _p50(r: Result) -> float:
    return statistics.median(r.times) if r.times else 0.0


def _cells(r: Result) -> list[str]:
    per_case = r.total_s / r.cases if r.cases else 0.0
    ratio = _p50(r) / r.baseline_s if r.baseline_s > 0 else float("nan")
    return [r.name, str(r.cases), str(r.returned), str(sum(r.errors.values())),
            str(len(r.errors)), str(len(r.failures)), f"{r.slowest_s * 1e3:.1f}",
            f"{_p50(r) * 1e6:.0f}", f"{per_case * 1e6:.0f}", f"{r.baseline_s * 1e6:.0f}",
            f"{ratio:.2f}x", f"{r.case_peak_bytes / 1024:.0f}", f"{r.peak_rss_kib / 1024:.0f}"]


_HEADER_SHOWN = [False]


def _line(r: Result) -> str:
    table = report.Table(COLUMNS, WIDTHS)
    line = table.add(*_cells(r))
    if not _HEADER_SHOWN[0]:
        _HEADER_SHOWN[0] = True
        return table.header() + "\n" + line
    return line


def as_dict(r: Result) -> dict[str, Any]:
    per_case = r.total_s / r.cases if r.cases else 0.0
    return {
        "target": r.name, "what": r.what, "cases": r.cases, "returned": r.returned,
        "typed_errors": sum(r.errors.values()), "distinct_errors": len(r.errors),
        "errors": dict(r.errors.most_common()),
        "failures": [f.__dict__ for f in r.failures],
        "slowest_s": r.slowest_s, "slowest_input_head": r.slowest_head,
        "p50_s": _p50(r), "per_case_s": per_case, "baseline_s": r.baseline_s,
        "ratio_p50": _p50(r) / r.baseline_s if r.baseline_s > 0 else None,
        "cpu_s": r.cpu_s, "traced_cases": r.traced, "case_peak_bytes": r.case_peak_bytes,
        "case_peak_input_head": r.case_peak_head,
        "peak_rss_kib": r.peak_rss_kib,
    }


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "fuzz",
        help="hypothesis fuzzing of every file reader and message decoder: typed errors only",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--cases", type=int, default=DEFAULT_CASES,
                   help=f"cases per target (default {DEFAULT_CASES:,})")
    p.add_argument("--seed", type=int, default=0, help="hypothesis seed (default 0)")
    p.add_argument("--jobs", type=int, default=1,
                   help="fuzzing processes, one target at a time each (default 1)")
    p.add_argument("--only", default="",
                   help="comma-separated target name prefixes, e.g. movingai,msg:scan")
    p.add_argument("--case-timeout-s", type=float, default=2.0,
                   help="CPU seconds one case may take before it counts as a hang (2)")
    p.add_argument("--max-map-cells", type=int, default=MAX_MAP_CELLS,
                   help=f"ANTFIELD_MAX_MAP_CELLS while fuzzing (default {MAX_MAP_CELLS:,})")
    p.add_argument("--save", type=Path, metavar="DIR",
                   help="write each target's slowest, most allocating and failing inputs "
                        "to DIR (TARGET-slowest.bin, ...) to reproduce them")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "fuzz")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from stack.errors import ConfigError

    command = report.command_line(args)
    if args.cases < 1 or not args.case_timeout_s > 0 or args.max_map_cells < 1 or args.jobs < 1:
        raise ConfigError("--cases, --jobs, --case-timeout-s and --max-map-cells must be "
                          "positive")
    t0 = time.monotonic()
    results, info = run_all(args)
    if not results:
        raise ConfigError(f"--only {args.only!r} names no target")
    elapsed = time.monotonic() - t0
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
        for r in results:
            for kind, data in r.inputs.items():
                (args.save / f"{r.name.replace(':', '-').replace('/', '-')}-{kind}.bin"
                 ).write_bytes(data)
    failures = [(r.name, f) for r in results for f in r.failures]
    ok = not failures
    out = {**info, "elapsed_s": elapsed, "pass": ok, "targets": [as_dict(r) for r in results]}
    table = report.Table(COLUMNS, WIDTHS)
    for r in results:
        table.add(*_cells(r))
    notes = [
        f"{len(results)} targets, {sum(r.cases for r in results):,} cases in {elapsed:.0f} s "
        f"({args.jobs} process{'es' if args.jobs > 1 else ''}); seed {args.seed}; a case may "
        f"take {args.case_timeout_s:g} s of CPU; maps limited to {args.max_map_cells:,} cells",
        "returned: the reader accepted the input; typed errors: it raised the project's "
        "own (AntfieldError; MessageError for decode); distinct: by type and message with "
        "numbers and quoted text taken out; failures: a traceback or a hang",
        "p50 ratio: median time per fuzz case against the reader on its valid input "
        "(baseline: median of 30 in the same run; wall time, on a shared machine; the "
        "traced cases left out); case peak: the largest Python allocation of one case "
        "(tracemalloc, on every tenth case); RSS peak: the process's VmHWM while the "
        "target ran (every case)",
    ]
    if args.json:
        print(json.dumps(out))
    else:
        for name, f in failures[:40]:
            print(f"FAIL {name} {f.kind}: {f.error} at {f.where}\n     input "
                  f"({f.input_len} B): {f.input_head}")
        print("\n".join(notes))
        print("PASS" if ok else f"FAIL: {len(failures)} failing cases")
    body = table.markdown() + "\n\n" + "\n".join(f"- {n}" for n in notes)
    if failures:
        body += "\n\nFailures:\n\n" + "\n".join(
            f"- {name} {f.kind}: {f.error} at {f.where}" for name, f in failures[:20])
    report.write(args, body, command=command,
                 seeds=f"hypothesis seed {args.seed} for every target (no example database)")
    return 0 if ok else 1


if __name__ == "__main__":
    print("usage: antfield bench fuzz [--cases N] [--seed S] [--json]", file=sys.stderr)
    sys.exit(2)
