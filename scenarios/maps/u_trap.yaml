# Paper Table 2: the U-shaped trap. The U opens toward the start and the goal sits
# behind its closed back, on the straight start-goal line, so classic APF pulled
# straight at the goal runs into the U and stops at the local minimum against its back
# wall; a planner-guided controller (IAPF with sub-goals) goes around an arm.
name: u_trap
description: "20 m x 20 m, U-shaped obstacle opening toward the start, goal behind it (Table 2)"
map:
  cells:
    rows: 20
    cols: 20
    rectangles:
      - {col: 6, row: 4, width: 8, height: 1}    # upper arm
      - {col: 6, row: 16, width: 8, height: 1}   # lower arm
      - {col: 13, row: 4, width: 1, height: 13}  # closed back, between start and goal
cell_m: 1.0
start: [2, 10]   # COL,ROW: left of the U's mouth
goal: [17, 10]   # right of the U's back
