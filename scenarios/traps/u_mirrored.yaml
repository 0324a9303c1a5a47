# Trap: Table 2's U mirrored and narrowed. The U opens toward the start on the right; the
# goal sits behind its closed back on the left, on the straight start-goal line.
name: trap_u_mirrored
description: "U opening to the right (toward the start), goal behind its back, no global planner"
map:
  cells:
    rows: 20
    cols: 20
    rectangles:
      - {col: 6, row: 5, width: 8, height: 1}    # upper arm
      - {col: 6, row: 14, width: 8, height: 1}   # lower arm
      - {col: 6, row: 5, width: 1, height: 10}   # closed back, between start and goal
cell_m: 1.0
start: [17, 9]
goal: [2, 9]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
