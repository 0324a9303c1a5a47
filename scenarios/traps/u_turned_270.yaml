# Trap: a U turned by 270 degrees and set off-centre: it opens upward, toward the start
# above it, and its left arm is 2 m from the map's edge. The start is above the left arm's
# side, so the short way round is the 2 m passage along the border, not the open side.
name: trap_u_turned_270
description: "U opening upward, left arm 2 m from the border, goal below its back, no global planner"
map:
  cells:
    rows: 20
    cols: 20
    rectangles:
      - {col: 2, row: 7, width: 1, height: 7}    # left arm
      - {col: 12, row: 7, width: 1, height: 7}   # right arm
      - {col: 2, row: 13, width: 11, height: 1}  # closed back, between start and goal
cell_m: 1.0
start: [5, 1]
goal: [6, 17]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
