"""A reference for MovingAI scenario lengths: octile distances without corner cutting."""

from __future__ import annotations

import heapq
import math

import numpy as np


def octile_strict(occ: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    """Reference Dijkstra for the shipped .scen: sqrt2 diagonals, no corner cutting."""
    rows, cols = occ.shape
    best = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == goal:
            return d
        if d > best[(r, c)]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                n = (r + dr, c + dc)
                if n == (r, c) or not (0 <= n[0] < rows and 0 <= n[1] < cols) or occ[n]:
                    continue
                if dr and dc and (occ[r, c + dc] or occ[r + dr, c]):
                    continue
                nd = d + (math.sqrt(2) if dr and dc else 1.0)
                if nd < best.get(n, math.inf):
                    best[n] = nd
                    heapq.heappush(heap, (nd, n))
    return math.inf
