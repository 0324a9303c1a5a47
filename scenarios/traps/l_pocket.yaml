# Trap: an L-shaped pocket. A wall in front of the start and a wall below it meet in a
# corner; the goal lies beyond that corner, so the straight pull runs into it.
name: trap_l_pocket
description: "L-shaped pocket: walls ahead and below meet between start and goal, no global planner"
map:
  cells:
    rows: 20
    cols: 20
    rectangles:
      - {col: 12, row: 3, width: 1, height: 12}  # wall ahead (x = 12..13 m)
      - {col: 4, row: 14, width: 9, height: 1}   # wall below (y = 5..6 m)
cell_m: 1.0
start: [6, 8]
goal: [16, 18]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
