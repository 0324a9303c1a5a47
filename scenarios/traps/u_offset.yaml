# Trap: Table 2's U with start and goal off its axis: the straight line from the start
# enters the U near its upper arm and leaves through its back toward a goal below the
# axis, so the short way round is not the side the line enters nearest.
name: trap_u_offset
description: "Table 2's U, start above and goal below its axis, no global planner"
map:
  cells:
    rows: 20
    cols: 20
    rectangles:
      - {col: 6, row: 4, width: 8, height: 1}    # upper arm
      - {col: 6, row: 16, width: 8, height: 1}   # lower arm
      - {col: 13, row: 4, width: 1, height: 13}  # closed back
cell_m: 1.0
start: [2, 7]
goal: [17, 12]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
