# Trap: a bottle. A wide chamber behind a 3 m mouth that faces the start; the goal lies
# behind the chamber's back. Once inside, the way out is the mouth behind the rover.
name: trap_c_bottle
description: "chamber with a 3 m mouth toward the start, goal behind its back, no global planner"
map:
  cells:
    rows: 22
    cols: 22
    rectangles:
      - {col: 6, row: 5, width: 8, height: 1}    # top
      - {col: 6, row: 16, width: 8, height: 1}   # bottom
      - {col: 13, row: 5, width: 1, height: 12}  # back, between start and goal
      - {col: 6, row: 5, width: 1, height: 5}    # front, above the mouth
      - {col: 6, row: 13, width: 1, height: 4}   # front, below the mouth
cell_m: 1.0
start: [2, 11]
goal: [19, 11]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
