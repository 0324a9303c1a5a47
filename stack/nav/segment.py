"""The exact corner-rule segment test, compiled (see :mod:`stack.nav.grid` for the rules)."""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt


@numba.njit(cache=True, nogil=True)
def segment_free_kernel(
    blocked: npt.NDArray[np.uint8], r0: int, c0: int, r1: int, c1: int, rule: int
) -> bool:
    """Exact corner-rule test of the segment between two cell centres.

    Works in doubled integer coordinates (X = 2 col + 1, Y = 2 row + 1), scaling y by
    the x extent so every comparison is an exact integer one. rule: 0 strict,
    1 no_squeeze, 2 cut_corners.
    """
    rows = blocked.shape[0]
    if blocked[r0, c0] or blocked[r1, c1]:
        return False
    if c0 > c1:
        r0, c0, r1, c1 = r1, c1, r0, c0
    X0 = 2 * c0 + 1
    X1 = 2 * c1 + 1
    Y0 = 2 * r0 + 1
    dX = X1 - X0
    dY = 2 * (r1 - r0)
    if dX == 0:
        lo, hi = min(r0, r1), max(r0, r1)
        for r in range(lo, hi + 1):
            if blocked[r, c0]:
                return False
        return True
    for c in range(c0, c1 + 1):
        xa = max(X0, 2 * c)
        xb = min(X1, 2 * c + 2)
        na = Y0 * dX + (xa - X0) * dY  # Y(xa) * dX
        nb = Y0 * dX + (xb - X0) * dY
        lo = min(na, nb)
        hi = max(na, nb)
        rlo = max(0, lo // (2 * dX) - 1)
        rhi = min(rows - 1, hi // (2 * dX) + 1)
        for r in range(rlo, rhi + 1):
            bottom = 2 * r * dX
            top = (2 * r + 2) * dX
            if rule == 0:
                touches = lo <= top and hi >= bottom
            elif dY == 0:
                touches = bottom < lo < top
            else:
                touches = lo < top and hi > bottom
            if touches and blocked[r, c]:
                return False
        if rule == 1 and c > c0 and dY != 0:
            # vertex crossing at X = 2c: Y * dX == na there when xa == 2c
            n = Y0 * dX + (2 * c - X0) * dY
            if n % (2 * dX) == 0:
                rv = n // (2 * dX)
                if 0 < rv < rows:
                    if dY > 0:
                        s1 = blocked[rv - 1, c]
                        s2 = blocked[rv, c - 1]
                    else:
                        s1 = blocked[rv - 1, c - 1]
                        s2 = blocked[rv, c]
                    if s1 and s2:
                        return False
    return True
