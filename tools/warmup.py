"""Compile every numba kernel once, so the first plan, scan or controller step of a new
checkout does not pay for it (``make`` runs this after installing).

numba caches compiled kernels beside their modules (``__pycache__/*.nbi``); a fresh
checkout has none, and the first call of each kernel would otherwise take seconds,
inside a timed run or a node's first tick.
"""

from __future__ import annotations

import sys
import time


def main() -> int:
    from stack.launch.prefork import warm_kernels

    t0 = time.perf_counter()
    print("compiling the numba kernels (once per checkout) ...", flush=True)
    warm_kernels()
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
