# Trap: a U turned by 90 degrees. It opens downward, toward the start below it; the goal
# is above its closed back.
name: trap_u_turned_90
description: "U opening downward (toward the start), goal above its back, no global planner"
map:
  cells:
    rows: 20
    cols: 20
    rectangles:
      - {col: 4, row: 5, width: 1, height: 8}    # left arm
      - {col: 15, row: 5, width: 1, height: 8}   # right arm
      - {col: 4, row: 5, width: 12, height: 1}   # closed back, between start and goal
cell_m: 1.0
start: [10, 17]
goal: [10, 2]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
