"""Run by tests/launch/test_prefork.py as ``python -m tests.helpers.prefork_child MODE
CODE``: prints what it can see of its process as one JSON line, then exits with CODE
(MODE ``sleep`` first sleeps until killed)."""

from __future__ import annotations

import json
import os
import signal
import sys
import time

if __name__ == "__main__":
    print(json.dumps({
        "name": __name__,
        "argv": sys.argv[1:],
        "env": os.environ.get("AF_PREFORK_TEST"),
        "pid": os.getpid(),
        "pgid": os.getpgid(0),
        "ppid": os.getppid(),
        "numpy_preloaded": "numpy" in sys.modules,
        "cwd": os.getcwd(),
        "nice": os.nice(0),
        "sched": [os.sched_getscheduler(0), os.sched_getparam(0).sched_priority],
        "sigpipe_ignored": signal.getsignal(signal.SIGPIPE) == signal.SIG_IGN,
    }), flush=True)
    print("to stderr", file=sys.stderr, flush=True)
    if sys.argv[1] == "sleep":
        time.sleep(60)
    sys.exit(int(sys.argv[2]))
