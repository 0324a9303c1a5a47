# Trap: the rover starts inside a 3 m wide corridor facing its closed end; the goal lies
# beyond that end, so the only way is back out of the corridor and round it.
name: trap_dead_end_corridor
description: "start inside a dead-end corridor facing its closed end, goal beyond it"
map:
  cells:
    rows: 20
    cols: 20
    rectangles:
      - {col: 4, row: 8, width: 12, height: 1}   # upper wall
      - {col: 4, row: 12, width: 12, height: 1}  # lower wall
      - {col: 15, row: 8, width: 1, height: 5}   # closed end
cell_m: 1.0
start: [6, 10]
goal: [18, 10]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
