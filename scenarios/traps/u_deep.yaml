# Trap: a deep U (10 m arms, deeper than Table 2's and longer than the LiDAR's 8 m range)
# on a 26 m x 20 m map: the back wall comes into view only once the rover is inside.
name: trap_u_deep
description: "U with 10 m arms, 8 m wide, opening toward the start, goal behind it, no global planner"
map:
  cells:
    rows: 20
    cols: 26
    rectangles:
      - {col: 6, row: 5, width: 10, height: 1}   # upper arm
      - {col: 6, row: 14, width: 10, height: 1}  # lower arm
      - {col: 15, row: 5, width: 1, height: 10}  # closed back
cell_m: 1.0
start: [2, 10]
goal: [21, 10]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 300, seed: 0}
