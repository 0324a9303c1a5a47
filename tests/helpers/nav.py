"""Point-set obstacles and scans of them for the controller tests, and the paper's force
constants (influence range D0, gains ETA and OMEGA, goal-distance exponent M)."""

from __future__ import annotations

import math

import numpy as np

from stack.nav.interfaces import Pose2D, ScanData

D0, ETA, OMEGA, M = 1.2, 5.0, 15.0, 2.0
ORIGIN = np.zeros(2)


def scan_of(points: np.ndarray, pose: Pose2D, beams: int = 360, range_max: float = 8.0) -> ScanData:
    """A scan whose returns are the given world points (one per beam, nearest kept)."""
    inc = 2.0 * math.pi / beams
    ranges = np.full(beams, np.inf)
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 2) - (pose.x, pose.y)
    r = np.hypot(rel[:, 0], rel[:, 1])
    ang = np.arctan2(rel[:, 1], rel[:, 0]) - pose.yaw
    idx = np.round(((ang + math.pi) % (2 * math.pi)) / inc).astype(int) % beams
    for i, ri in zip(idx, r, strict=True):
        ranges[i] = min(ranges[i], ri)
    return ScanData(ranges.astype(np.float32), -math.pi, inc, range_max)


def wall(x0: float, y0: float, x1: float, y1: float, step: float = 0.02) -> np.ndarray:
    n = max(2, int(math.hypot(x1 - x0, y1 - y0) / step) + 1)
    return np.stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)], axis=1)


def circle(cx: float, cy: float, r: float = 0.35, n: int = 720) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def corridor_scan(pose: Pose2D, half_width: float = 0.6) -> ScanData:
    """A scan inside an endless corridor |y| <= half_width along x."""
    inc = 2 * math.pi / 360
    ang = pose.yaw - math.pi + inc * np.arange(360)
    s = np.sin(ang)
    with np.errstate(divide="ignore"):
        r = np.where(s > 0, (half_width - pose.y) / s, (-half_width - pose.y) / s)
    r = np.where(np.abs(s) < 1e-9, np.inf, r)
    r = np.where(r > 8.0, np.inf, r)
    return ScanData(r.astype(np.float32), -math.pi, inc, 8.0)
