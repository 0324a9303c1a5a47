"""A forked node handles SIGPIPE as an exec'd Python does (ignored: a write to a closed
socket is an error, not the process's death). With TLS links a peer closing its socket
killed forked nodes with SIGPIPE (exit -13) while exec'd ones went on."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from stack.launch.prefork import Prefork
from tests.helpers.procs import alive

PY = sys.executable
CHILD = "tests.helpers.prefork_child"

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG and SCM_RIGHTS on Linux")


def test_a_forked_child_ignores_sigpipe_like_an_execd_one() -> None:
    execd = subprocess.run([PY, "-m", CHILD, "exit", "0"], capture_output=True, text=True,
                           timeout=60, check=True)
    expected = json.loads(execd.stdout.splitlines()[0])["sigpipe_ignored"]
    assert expected is True
    pf = Prefork([CHILD], warm=False)
    try:
        assert pf.wait_ready(30), pf.stderr_lines
        child = pf.spawn([PY, "-m", CHILD, "exit", "0"], dict(os.environ))
        assert child is not None and child.stdout is not None, pf.error
        info = json.loads(child.stdout.readline())
        assert child.wait(10) == 0
    finally:
        pf.close()
    assert not alive(pf.pid)
    assert info["sigpipe_ignored"] is expected
