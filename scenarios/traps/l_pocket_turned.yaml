# Trap: an L-shaped pocket turned and mirrored on a 24 m x 24 m map, with unequal legs:
# the wall above the start is long, the wall to its left short, and the goal lies up and
# to the left beyond the corner where they meet.
name: trap_l_pocket_turned
description: "L-shaped pocket: walls above and to the left meet between start and goal, 24 m map"
map:
  cells:
    rows: 24
    cols: 24
    rectangles:
      - {col: 7, row: 7, width: 13, height: 1}   # long wall above
      - {col: 7, row: 7, width: 1, height: 8}    # short wall to the left
cell_m: 1.0
start: [14, 13]
goal: [3, 3]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
