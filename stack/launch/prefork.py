"""Start node processes by forking a template that has already imported them.

A node process spends most of its start-up importing numpy, pydantic and numba and
loading its compiled kernels (0.6-1 s of CPU each), which on two cores puts the first
velocity command of a five-process graph seconds after launch. The template (a
"zygote", as Android and Chromium start their processes) imports the node modules and
loads every kernel once, then forks one child per node on request. Each child is still
its own process, with its own PID, process group, stdio pipes and Zenoh session (the
template never opens one: a fork would not carry the session's threads), and runs the
node module as ``python -m MODULE`` would (:func:`runpy.run_module` as ``__main__``).

The launcher talks to the template over a ``SOCK_SEQPACKET`` socket pair: a request is
one JSON packet with the child's argv, environment and working directory, carrying its
stdin, stdout and stderr descriptors (``SCM_RIGHTS``); the template answers with the
child's PID, and later with its exit status (the template is the child's parent, so only
it can reap it). The template dies with the launcher, and its children with it
(``PR_SET_PDEATHSIG``): no orphans. Anything the template cannot run (another
interpreter, a script, a template that died) is started by exec as before.
"""

from __future__ import annotations

import ctypes
import gc
import importlib
import io
import json
import logging
import os
import runpy
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from typing import IO, Any

import setproctitle

_PR_SET_PDEATHSIG = 1
_MAX_PACKET = 1 << 20


def die_with_parent(sig: int = signal.SIGKILL) -> None:
    """``PR_SET_PDEATHSIG`` (Linux): this process gets ``sig`` when its parent ends;
    SIGKILL for a node, SIGTERM for the recorder, which then closes its file."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def set_nice(nice: int) -> None:
    """Add ``nice`` to this process's niceness; a refused raise of priority is a warning
    on stderr, not an error (the node runs at the niceness it has)."""
    if nice:
        try:
            os.nice(nice)
        except OSError as err:
            os.write(2, f"antfield: cannot set nice {nice}: {err.strerror}\n".encode())


def set_realtime(priority: int) -> None:
    """Run this process under ``SCHED_FIFO`` at ``priority`` (1-98), as ros2_control's
    controller manager runs its loop; threads started later (Zenoh's receiving threads
    among them) inherit it. Refused without the privilege
    (``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO``): a warning on stderr, and the node runs at
    normal priority. The kernel's RT throttling (``sched_rt_runtime_us``) keeps a share
    of the CPU for other processes whatever the node does."""
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as err:
            os.write(2, f"antfield: cannot run at realtime priority {priority} "
                        f"(SCHED_FIFO): {err.strerror}; running at normal priority\n"
                        .encode())


def child_setup(nice: int = 0, realtime: int = 0) -> None:
    """In a node process before it runs: die with the parent, then take its niceness
    and scheduling policy."""
    die_with_parent()
    set_nice(nice)
    set_realtime(realtime)


def module_of(argv: Sequence[str]) -> str | None:
    """``MODULE`` when ``argv`` is this interpreter's ``python -m MODULE ...``."""
    if len(argv) >= 3 and argv[0] == sys.executable and argv[1] == "-m":
        return argv[2]
    return None


# --- the launcher's side -------------------------------------------------------------------


class ForkedProcess:
    """A node forked by the template, with the part of :class:`subprocess.Popen` the
    supervisor uses: ``pid``, ``returncode``, ``poll``, ``wait``, ``stdout``, ``stderr``."""

    def __init__(self, pid: int, stdout: IO[bytes], stderr: IO[bytes]) -> None:
        self.pid = pid
        self.stdout: IO[bytes] | None = stdout
        self.stderr: IO[bytes] | None = stderr
        self.returncode: int | None = None
        self._exited = threading.Event()

    def _set_exit(self, returncode: int) -> None:
        self.returncode = returncode
        self._exited.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._exited.wait(timeout):
            raise subprocess.TimeoutExpired([str(self.pid)], timeout or 0.0)
        assert self.returncode is not None
        return self.returncode


class Prefork:
    """The launcher's handle on a template process that preloads ``modules``.

    ``fork=True`` forks the template from the calling process, which must then have
    no other Python threads and no Zenoh session: the template starts with everything
    the caller imported (the launcher has imported every node module to check the
    graph) and needs only the warm-up. Otherwise the template is a fresh interpreter
    that imports ``modules`` itself."""

    def __init__(self, modules: Sequence[str], *, fork: bool = False,
                 warm: bool = True) -> None:
        self.modules = list(dict.fromkeys(modules))
        self._sock, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.stderr_lines: list[str] = []
        """What an exec'd template printed (an import error, say)."""
        self.proc: subprocess.Popen[bytes] | None = None
        self.pid: int
        self._err_reader: threading.Thread | None = None
        if fork:
            if threading.active_count() > 1:
                raise RuntimeError("Prefork(fork=True) needs a single-threaded caller")
            pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    self._sock.close()
                    os.setpgid(0, 0)
                    die_with_parent()
                    signal.signal(signal.SIGINT, signal.SIG_IGN)
                    signal.signal(signal.SIGTERM, signal.SIG_DFL)
                    code = serve(theirs.detach(), self.modules, warm=warm)
                finally:
                    os._exit(code)
            self.pid = pid
        else:
            argv = [sys.executable, "-m", "stack.launch.prefork", str(theirs.fileno()),
                    "--warm" if warm else "--no-warm", *self.modules]
            self.proc = subprocess.Popen(
                argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE, pass_fds=(theirs.fileno(),), process_group=0,
                preexec_fn=die_with_parent,
            )
            self.pid = self.proc.pid
            self._err_reader = threading.Thread(target=self._read_stderr, daemon=True)
            self._err_reader.start()
        theirs.close()
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._replies: dict[int, dict[str, Any]] = {}
        self._replied = threading.Condition()
        self._children: dict[int, ForkedProcess] = {}
        self._early_exits: dict[int, int] = {}
        self._next_id = 0
        self._dead = False
        self.error = ""
        self._reader = threading.Thread(target=self._read, name="prefork", daemon=True)
        self._reader.start()

    def wait_ready(self, timeout: float) -> bool:
        """True once the template has imported and warmed everything."""
        return self._ready.wait(timeout) and not self._dead

    @property
    def alive(self) -> bool:
        return self._ready.is_set() and not self._dead

    def spawn(self, argv: Sequence[str], env: Mapping[str, str], timeout: float = 5.0, *,
              nice: int = 0, realtime: int = 0) -> ForkedProcess | None:
        """Fork ``argv`` (``python -m MODULE ...``) from the template, with its stdout and
        stderr on fresh pipes; None when the template cannot (the caller execs instead)."""
        module = module_of(argv)
        if module is None or not self.alive:
            return None
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        null = os.open(os.devnull, os.O_RDONLY)
        with self._lock:
            self._next_id += 1
            rid = self._next_id
            req = {"id": rid, "module": module, "argv": list(argv[3:]), "env": dict(env),
                   "cwd": os.getcwd(), "nice": int(nice),
                   "realtime": int(realtime)}
            try:
                socket.send_fds(self._sock, [json.dumps(req).encode()], [null, out_w, err_w])
                sent = True
            except OSError as err:
                self.error, sent = f"cannot reach the template: {err}", False
        for fd in (null, out_w, err_w):
            os.close(fd)
        if not sent:
            os.close(out_r)
            os.close(err_r)
            return None
        deadline = time.monotonic() + timeout
        with self._replied:
            while rid not in self._replies and not self._dead:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._replied.wait(left)
            reply = self._replies.pop(rid, None)
        if reply is None or "pid" not in reply:
            os.close(out_r)
            os.close(err_r)
            self.error = str((reply or {}).get("error", "no answer from the template"))
            return None
        pid = int(reply["pid"])
        child = ForkedProcess(pid, os.fdopen(out_r, "rb"), os.fdopen(err_r, "rb"))
        with self._lock:
            self._children[pid] = child
            early = self._early_exits.pop(pid, None)
        if early is not None:
            child._set_exit(early)
        return child

    def _read_stderr(self) -> None:
        assert self.proc is not None and self.proc.stderr is not None
        for raw in iter(self.proc.stderr.readline, b""):
            self.stderr_lines.append(raw.decode("utf-8", "replace").rstrip("\n"))

    def _read(self) -> None:
        while True:
            try:
                data = self._sock.recv(_MAX_PACKET)
            except OSError:
                data = b""
            if not data:
                break
            msg = json.loads(data)
            if "ready" in msg:
                self._ready.set()
            elif "exit" in msg:
                pid, rc = int(msg["exit"]), int(msg["returncode"])
                with self._lock:
                    child = self._children.pop(pid, None)
                    if child is None:
                        self._early_exits[pid] = rc
                if child is not None:
                    child._set_exit(rc)
            elif "id" in msg:
                with self._replied:
                    self._replies[int(msg["id"])] = msg
                    self._replied.notify_all()
        self._dead = True
        self._ready.set()
        with self._replied:
            self._replied.notify_all()
        with self._lock:
            orphans = list(self._children.values())
            self._children.clear()
        for child in orphans:  # PR_SET_PDEATHSIG killed them with the template
            child._set_exit(-signal.SIGKILL)

    def close(self, timeout: float = 2.0) -> None:
        """Stop the template (its remaining children die with it)."""
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        if self.proc is not None:
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        else:
            deadline = time.monotonic() + timeout
            while os.waitpid(self.pid, os.WNOHANG)[0] == 0:
                if time.monotonic() > deadline:
                    os.kill(self.pid, signal.SIGKILL)
                    os.waitpid(self.pid, 0)
                    break
                time.sleep(0.005)
        self._sock.close()
        self._reader.join(timeout=1.0)
        if self._err_reader is not None:
            self._err_reader.join(timeout=1.0)


# --- the template's side -------------------------------------------------------------------


def warm_kernels() -> None:
    """Load (or, in a fresh checkout, compile) every numba kernel a node calls: one plan
    with every planner, and a short simulated drive of every controller past a moving
    disc, so the tracker and the speed chooser run too (a kernel first called mid-run
    compiles there, for seconds, and the node misses its period meanwhile)."""
    import numpy as np

    from robot_sim.lidar import Lidar
    from robot_sim.sim import simulate
    from robot_sim.world import MovingObstacle, World, WorldSpec
    from stack.nav.controllers import controllers, make_controller
    from stack.nav.grid import GridMap
    from stack.nav.interfaces import Pose2D
    from stack.nav.planners import planners, run_planner

    occ = np.zeros((8, 8), dtype=bool)
    occ[2:4, 2:4] = True
    grid = GridMap(occ, name="warm-up")
    for name in planners():
        run_planner(name, grid, (7, 0), (0, 7), seed=0)
    grid.segment_free((0, 0), (7, 7))
    disc = MovingObstacle(id="m", radius_m=0.35, waypoints=((6.5, 1.0), (1.0, 6.5)),
                          speed_m_s=0.4)
    world = World(grid, WorldSpec(moving=(disc,)))
    route = np.array([[0.5, 0.5], [4.5, 5.5], [7.5, 7.5]])
    for name in controllers():
        ctl = make_controller(name, {"control_period_s": 0.1, "mode": "subgoals"})
        simulate(world, Pose2D(0.5, 0.5, 0.8), (7.5, 7.5), route, ctl, Lidar(seed=0),
                 dt=0.1, max_time_s=3.0, on_collision="continue")
    # the trap escape's search runs only once a trap is seen: call it here as well
    from stack.nav.controllers.escape import EscapeParams, plan_escape

    wall = np.zeros((16, 16), dtype=bool)
    wall[8, 2:14] = True
    plan_escape(wall, (0.0, 0.0), 0.2, np.array([0.5, 1.6]), np.array([2.5, 1.6]),
                EscapeParams())


def _child(sock: socket.socket, req: dict[str, Any], fds: list[int]) -> None:
    """In the forked child: become the node process, run its module, never return."""
    code = 1
    try:
        sock.close()
        os.setpgid(0, 0)
        die_with_parent()
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        # as a freshly exec'd Python has it: a write to a socket the peer closed (Zenoh's
        # TLS links write without MSG_NOSIGNAL) is an error, not the node's death
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        set_nice(int(req.get("nice", 0)))
        set_realtime(int(req.get("realtime", 0)))
        sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False))
        sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), write_through=True)
        sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), write_through=True)
        os.environ.clear()
        os.environ.update(req["env"])
        os.chdir(req["cwd"])
        sys.argv = ["-m", *req["argv"]]
        # ps, top and pgrep show what an exec'd node shows, not the launcher's command line
        setproctitle.setproctitle(" ".join([sys.executable, "-m", req["module"], *req["argv"]]))
        sys.modules.pop(req["module"], None)  # as under ``python -m``: run as __main__ only
        runpy.run_module(req["module"], run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as stop:
        if stop.code is None:
            code = 0
        elif isinstance(stop.code, int):
            code = stop.code
        else:
            print(stop.code, file=sys.stderr)
            code = 1
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        try:
            # what interpreter exit would do for the node, without the template's atexit
            # handlers (they belong to the launcher it was forked from)
            for t in threading.enumerate():
                if t is not threading.main_thread() and not t.daemon:
                    t.join(5.0)
            logging.shutdown()
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _returncode(status: int) -> int:
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def serve(fd: int, modules: Sequence[str], *, warm: bool) -> int:
    """The template: preload ``modules``, then fork a child per request until the
    launcher closes the socket."""
    t0 = time.perf_counter()
    setproctitle.setproctitle(f"antfield prefork template ({len(modules)} node modules)")
    sock = socket.socket(fileno=fd)
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception as err:  # the node's own start reports it properly
            print(f"prefork: cannot preload {name}: {err}", file=sys.stderr)
    if warm:
        try:
            warm_kernels()
        except Exception as err:
            print(f"prefork: warm-up failed: {err}", file=sys.stderr)
    gc.collect()
    gc.freeze()  # children share these pages instead of copying them on collection
    sock.sendall(json.dumps({"ready": round(time.perf_counter() - t0, 3)}).encode())
    children: set[int] = set()
    while True:
        readable, _, _ = select.select([sock], [], [], 0.02)
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            children.discard(pid)
            sock.sendall(json.dumps({"exit": pid, "returncode": _returncode(status)}).encode())
        if not readable:
            continue
        try:
            data, fds, _, _ = socket.recv_fds(sock, _MAX_PACKET, 3)
        except OSError:
            data, fds = b"", []
        if not data:
            break
        req = json.loads(data)
        if len(fds) != 3:
            for f in fds:
                os.close(f)
            sock.sendall(json.dumps({"id": req.get("id"), "error": "want 3 descriptors"}).encode())
            continue
        pid = os.fork()
        if pid == 0:
            _child(sock, req, list(fds))
        for f in fds:
            os.close(f)
        children.add(pid)
        sock.sendall(json.dumps({"id": req["id"], "pid": pid}).encode())
    for pid in children:  # the launcher is gone or done: take the rest with us
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 2 or args[1] not in ("--warm", "--no-warm"):
        print("usage: python -m stack.launch.prefork FD --warm|--no-warm MODULE ...",
              file=sys.stderr)
        return 2
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the launcher stops it by closing the socket
    return serve(int(args[0]), args[2:], warm=args[1] == "--warm")


if __name__ == "__main__":
    sys.exit(main())
