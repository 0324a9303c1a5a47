"""stack.nav.controllers.iapf: the look-ahead point turned past an obstacle across the
leg (``bypass``; Table 3's obstacles added on the plan)."""

from __future__ import annotations

import math

import numpy as np

from stack.nav.controllers.iapf import IapfController, IapfParams
from stack.nav.interfaces import Pose2D, Velocity
from tests.helpers.nav import scan_of, wall

LEG = np.array([[0.0, 0.0], [6.0, 0.0], [10.0, -3.0]])
BOX = np.vstack([wall(1.2, -0.4, 1.2, 0.4), wall(1.2, 0.4, 2.0, 0.4),
                 wall(1.2, -0.4, 2.0, -0.4)])  # the faces a robot at the origin sees


def target_after_one_call(points: np.ndarray, path: np.ndarray = LEG,
                          pose: Pose2D | None = None, **kw: object) -> np.ndarray:
    pose = pose or Pose2D(0.0, 0.0, 0.0)
    c = IapfController(IapfParams(**kw))  # type: ignore[arg-type]
    c.set_path(path)
    c.compute_command(pose, Velocity(), scan_of(points, pose))
    return np.asarray(c.last_field_target)


def test_a_free_leg_keeps_the_look_ahead_point_on_it() -> None:
    far = wall(0.0, 2.5, 6.0, 2.5)
    assert np.allclose(target_after_one_call(far), [0.5, 0.0], atol=1e-9)


def test_an_obstacle_across_the_leg_turns_the_point_to_a_free_side() -> None:
    t = target_after_one_call(BOX)
    assert abs(math.hypot(*t) - 0.5) < 1e-9  # lookahead_m from the robot
    bearing = math.atan2(t[1], t[0])
    assert abs(bearing) >= math.radians(20)  # clear of the box's corner at (1.2, +-0.4)
    corner = np.array([1.2, 0.4 * math.copysign(1.0, bearing)])
    u = t / np.linalg.norm(t)
    assert abs(corner[0] * u[1] - corner[1] * u[0]) >= 0.3 - 1e-9  # bypass_clearance_m


def test_the_bypass_keeps_its_side_and_starts_where_the_robot_leans() -> None:
    left = target_after_one_call(BOX, pose=Pose2D(0.0, 0.05, 0.0))
    right = target_after_one_call(BOX, pose=Pose2D(0.0, -0.05, 0.0))
    assert left[1] > 0.05 and right[1] < -0.05


def test_no_bypass_without_a_global_plan_or_when_off() -> None:
    """[start, goal] (Table 2, the traps) is the trap escapes' business."""
    straight = np.array([[0.0, 0.0], [6.0, 0.0]])
    assert abs(target_after_one_call(BOX, path=straight)[1]) < 1e-9
    assert abs(target_after_one_call(BOX, bypass=False)[1]) < 1e-9


def test_a_bypass_that_finds_no_way_gives_up_to_the_escapes() -> None:
    """Bounded: a leg closed by a wall wider than any turn keeps no bypass past
    ``bypass_max_s`` (the stall and escape machinery then takes over)."""
    c = IapfController(IapfParams(bypass_max_s=2.0, subgoals={"escape": False}))
    c.set_path(LEG)
    pose = Pose2D(0.0, 0.0, 0.0)
    scan = scan_of(np.vstack([BOX, wall(1.2, -3.0, 1.2, 3.0)]), pose)
    sides = []
    for _ in range(40):  # 4 s of calls at the default 0.1 s period, standing still
        c.compute_command(pose, Velocity(), scan)
        sides.append(c.bypass_side)
    assert sides[0] != 0.0 and sides[-1] == 0.0
