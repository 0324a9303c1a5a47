"""World: scripted motion, added obstacles, exact clearance and collision detection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from robot_sim.world import AddedObstacle, MovingObstacle, World, WorldSpec
from stack.errors import ConfigError
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D


def _grid(rows: int = 6, cols: int = 6, blocked: tuple[tuple[int, int], ...] = ()) -> GridMap:
    occ = np.zeros((rows, cols), dtype=bool)
    for cell in blocked:
        occ[cell] = True
    return GridMap(occ)


def _mover(mode: str = "pingpong", **kw: object) -> MovingObstacle:
    return _mover_from({"mode": mode, **kw})


def _mover_from(kw: dict[str, object]) -> MovingObstacle:
    args: dict[str, object] = {
        "id": "a",
        "radius_m": 0.3,
        "waypoints": ((0.0, 0.0), (2.0, 0.0), (2.0, 1.0)),
        "speed_m_s": 1.0,
        "mode": "pingpong",
    }
    args.update(kw)
    return MovingObstacle.model_validate(args)


# --- scripted motion -----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("mode", "t", "expected"),
    [
        ("once", 0.0, (0.0, 0.0)),
        ("once", 1.5, (1.5, 0.0)),
        ("once", 2.5, (2.0, 0.5)),
        ("once", 3.0, (2.0, 1.0)),
        ("once", 100.0, (2.0, 1.0)),
        ("pingpong", 3.5, (2.0, 0.5)),
        ("pingpong", 4.0, (2.0, 0.0)),
        ("pingpong", 5.0, (1.0, 0.0)),
        ("pingpong", 6.0, (0.0, 0.0)),
        ("pingpong", 7.25, (1.25, 0.0)),
        ("loop", 3.0, (2.0, 1.0)),
        # closing leg (2, 1) -> (0, 0) has length sqrt(5)
        ("loop", 3.0 + math.sqrt(5) / 2, (1.0, 0.5)),
        ("loop", 3.0 + math.sqrt(5) + 1.0, (1.0, 0.0)),
    ],
)
def test_positions_along_scripted_motion(
    mode: str, t: float, expected: tuple[float, float]
) -> None:
    x, y = _mover(mode).position_at(t)
    assert x == pytest.approx(expected[0], abs=1e-12)
    assert y == pytest.approx(expected[1], abs=1e-12)


def test_start_delay_and_per_leg_speeds() -> None:
    m = _mover("once", speed_m_s=(2.0, 0.5), start_delay_s=1.0)
    assert m.position_at(0.5) == (0.0, 0.0)
    assert m.position_at(1.0) == (0.0, 0.0)
    assert m.position_at(1.5) == pytest.approx((1.0, 0.0))
    assert m.position_at(2.0) == pytest.approx((2.0, 0.0))
    assert m.position_at(3.0) == pytest.approx((2.0, 0.5))
    assert m.max_speed_m_s == 2.0


def test_zero_speed_leg_stops_the_obstacle() -> None:
    m = _mover("loop", speed_m_s=(1.0, 0.0, 1.0))
    assert m.position_at(1.0) == pytest.approx((1.0, 0.0))
    for t in (2.0, 5.0, 1e6):
        assert m.position_at(t) == pytest.approx((2.0, 0.0))


def test_single_waypoint_is_stationary() -> None:
    m = MovingObstacle(id="s", radius_m=0.5, waypoints=((3.0, 4.0),), speed_m_s=1.0)
    assert m.legs == 0
    assert m.position_at(10.0) == (3.0, 4.0)


def test_obstacles_at_is_deterministic_and_shaped() -> None:
    spec = WorldSpec(moving=(_mover(), _mover("loop", id="b", radius_m=0.5)))
    w = World(_grid(), spec)
    a = w.obstacles_at(2.5)
    assert a.shape == (2, 3)
    np.testing.assert_array_equal(a, World(_grid(), spec).obstacles_at(2.5))
    np.testing.assert_allclose(a[:, 2], [0.3, 0.5])
    assert World(_grid()).obstacles_at(1.0).shape == (0, 3)


# --- added obstacles -----------------------------------------------------------------------
def test_added_obstacles_appear_exactly_at_t() -> None:
    spec = WorldSpec(
        added=(
            AddedObstacle(t_appear_s=5.0, cells=((1, 1),)),
            AddedObstacle(t_appear_s=8.0, rects=((4, 5, 3, 3),)),
        )
    )
    w = World(_grid(blocked=((0, 0),)), spec)
    before = w.occupancy_at(math.nextafter(5.0, 0.0)).occupancy
    at = w.occupancy_at(5.0).occupancy
    assert before.sum() == 1 and not before[1, 1]
    assert at.sum() == 2 and at[1, 1]
    late = w.occupancy_at(8.0).occupancy
    assert late.sum() == 2 + 6 and late[3:5, 3:6].all()
    assert w.occupancy_at(6.0) is w.occupancy_at(7.9)
    assert w.change_times == (5.0, 8.0)


def test_static_world_returns_its_grid() -> None:
    g = _grid(blocked=((2, 2),))
    assert World(g).occupancy_at(123.0) is g


def test_added_cell_outside_map_is_refused() -> None:
    spec = WorldSpec(added=(AddedObstacle(id="rock", t_appear_s=1.0, cells=((0, 6),)),))
    with pytest.raises(ConfigError, match=r"'rock'.*cell 6,0 \(COL,ROW\) is outside"):
        World(_grid(), spec)


# --- clearance -----------------------------------------------------------------------------
def test_clearance_next_to_a_wall_and_a_corner() -> None:
    # cell (2, 2) spans x in [2, 3], y in [3, 4] on a 6x6 map
    w = World(_grid(blocked=((2, 2),)))
    assert w.clearance((1.5, 3.5), 0.25, 0.0) == pytest.approx(0.25)
    assert w.clearance((3.25, 3.75), 0.2, 0.0) == pytest.approx(0.05)
    assert w.clearance((1.5, 2.5), 0.2, 0.0) == pytest.approx(math.sqrt(0.5) - 0.2)
    assert w.clearance((2.5, 3.5), 0.2, 0.0) == pytest.approx(-0.2)
    assert w.nearest((1.5, 3.5), 0.25, 0.0)[1] == "static"


def test_clearance_to_border_and_outside() -> None:
    w = World(_grid())
    c, what = w.nearest((0.3, 3.0), 0.1, 0.0)
    assert what == "border" and c == pytest.approx(0.2)
    assert w.clearance((5.9, 3.0), 0.1, 0.0) == pytest.approx(0.0)
    assert w.clearance((-0.5, 3.0), 0.1, 0.0) == pytest.approx(-0.6)


def test_clearance_near_a_moving_disc() -> None:
    m = MovingObstacle(id="dog", radius_m=0.5, waypoints=((1.0, 3.0), (5.0, 3.0)),
                       speed_m_s=1.0, mode="once")
    w = World(_grid(), WorldSpec(moving=(m,)))
    c, what = w.nearest(Pose2D(3.0, 4.0, 1.0), 0.2, 2.0)
    assert what == "moving:dog"
    assert c == pytest.approx(1.0 - 0.5 - 0.2)
    # by t = 3 the disc centre is at (4, 3), sqrt(2) from the robot
    assert w.clearance((3.0, 4.0), 0.2, 3.0) == pytest.approx(math.sqrt(2) - 0.7)


def test_clearance_matches_brute_force_on_a_large_sparse_map() -> None:
    rng = np.random.default_rng(7)
    occ = rng.random((40, 50)) < 0.01
    g = GridMap(occ, cell_m=0.5, origin=(-3.0, 2.0))
    w = World(g)
    rr, cc = np.nonzero(occ)
    xlo = -3.0 + 0.5 * cc
    ylo = 2.0 + 0.5 * (40 - 1 - rr)
    for x, y in rng.uniform((-3.0, 2.0), (-3.0 + 25.0, 2.0 + 20.0), size=(300, 2)):
        dx = np.maximum(np.maximum(xlo - x, x - xlo - 0.5), 0)
        dy = np.maximum(np.maximum(ylo - y, y - ylo - 0.5), 0)
        border = min(x + 3.0, 22.0 - x, y - 2.0, 22.0 - y)
        ref = min(float(np.hypot(dx, dy).min()), border)
        assert w.clearance((x, y), 0.0, 0.0) == pytest.approx(ref, abs=1e-12)


# --- collisions ----------------------------------------------------------------------------
def test_collision_when_touching() -> None:
    w = World(_grid(blocked=((2, 2),)))
    ev = w.collision_at((1.75, 3.5), 0.25, 3.0)
    assert ev is not None and ev.what == "static" and ev.t == 3.0 and (ev.x, ev.y) == (1.75, 3.5)
    assert w.collision_at((1.7, 3.5), 0.25, 3.0) is None
    # rounding in a touching pose is reported, never hidden
    assert w.collision_at((1.2 + 0.35, 3.5), 0.45, 0.0) is not None


def test_collision_kinds() -> None:
    m = MovingObstacle(id="m1", radius_m=0.5, waypoints=((4.0, 1.0),), speed_m_s=0.0)
    spec = WorldSpec(moving=(m,), added=(AddedObstacle(t_appear_s=2.0, cells=((0, 5),)),))
    w = World(_grid(), spec)
    assert (ev := w.collision_at((4.0, 1.6), 0.2, 0.0)) is not None and ev.what == "moving:m1"
    assert w.collision_at((5.5, 5.5), 0.2, 1.0) is None
    assert (ev := w.collision_at((5.5, 5.5), 0.2, 2.0)) is not None and ev.what == "added"
    assert (ev := w.collision_at((0.1, 3.0), 0.2, 0.0)) is not None and ev.what == "border"


def test_first_contact_robot_driving_into_a_wall() -> None:
    w = World(_grid(blocked=((2, 4),)))  # cell spans x in [4, 5], y in [3, 4]
    ev = w.first_contact((0.5, 3.5), (4.5, 3.5), 0.0, 8.0, 0.25, tol_m=1e-6)
    assert ev is not None and ev.what == "static"
    assert ev.x == pytest.approx(3.75, abs=2e-6)
    assert ev.t == pytest.approx(6.5, abs=4e-6)
    assert w.first_contact((0.5, 3.5), (3.5, 3.5), 0.0, 8.0, 0.25) is None


def test_first_contact_catches_a_fast_obstacle_between_steps() -> None:
    # a 0.1 m disc crossing the robot's path at 20 m/s: at t = 0 and t = 1 it is far away
    m = MovingObstacle(id="bird", radius_m=0.1, waypoints=((3.0, -7.0), (3.0, 13.0)),
                       speed_m_s=20.0, mode="once")
    w = World(_grid(), WorldSpec(moving=(m,)))
    assert w.collision_at((3.0, 3.0), 0.2, 0.0) is None
    assert w.collision_at((3.0, 3.0), 0.2, 1.0) is None
    ev = w.first_contact((3.0, 3.0), (3.0, 3.0), 0.0, 1.0, 0.2)
    assert ev is not None and ev.what == "moving:bird"
    assert ev.t == pytest.approx((10.0 - 0.3) / 20.0, abs=1e-4)


def test_first_contact_with_an_obstacle_appearing_on_the_robot() -> None:
    spec = WorldSpec(added=(AddedObstacle(t_appear_s=0.3, cells=((2, 2),)),))
    w = World(_grid(), spec)
    ev = w.first_contact((2.5, 3.5), (2.5, 3.5), 0.0, 1.0, 0.2)
    assert ev is not None and ev.what == "added" and ev.t == 0.3


# --- validation ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"speed_m_s": -0.5}, r"speed_m_s must be >= 0"),
        ({"speed_m_s": (1.0, -1.0)}, r"speed_m_s must be >= 0"),
        ({"waypoints": ()}, r"waypoints must hold at least one"),
        ({"radius_m": 0.0}, r"radius_m must be a positive"),
        ({"radius_m": -1.0}, r"radius_m must be a positive"),
        ({"start_delay_s": -1.0}, r"start_delay_s must be >= 0"),
        ({"speed_m_s": (1.0, 1.0, 1.0)}, r"speed_m_s has 3 values but mode 'pingpong'.*2 legs"),
        ({"mode": "bounce"}, r"mode"),
        ({"colour": "red"}, r"colour\n.*Extra inputs are not permitted"),
    ],
)
def test_moving_obstacle_validation(change: dict[str, object], match: str) -> None:
    with pytest.raises(ValidationError, match=match):
        _mover_from(change)


def test_spec_validation() -> None:
    with pytest.raises(ValidationError, match="repeated: a"):
        WorldSpec(moving=(_mover(), _mover()))
    with pytest.raises(ValidationError, match="at least one of cells or rects"):
        AddedObstacle(t_appear_s=1.0)
    with pytest.raises(ValidationError, match="t_appear_s must be >= 0"):
        AddedObstacle(t_appear_s=-1.0, cells=((0, 0),))
    with pytest.raises(ValidationError, match="frozen"):
        _mover().radius_m = 2.0  # type: ignore[misc]
