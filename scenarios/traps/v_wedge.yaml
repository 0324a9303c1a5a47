# Trap: a V-shaped wedge of two staircase walls whose apex points at the goal; the rover
# is funnelled into the apex. No straight wall anywhere to follow along an axis.
name: trap_v_wedge
description: "V-shaped wedge of diagonal staircase walls, apex between start and goal"
map:
  cells:
    rows_text:
      - "...................."
      - "...................."
      - "....##.............."
      - ".....##............."
      - "......##............"
      - ".......##..........."
      - "........##.........."
      - ".........##........."
      - "..........##........"
      - "...........##......."
      - "...........##......."
      - "..........##........"
      - ".........##........."
      - "........##.........."
      - ".......##..........."
      - "......##............"
      - ".....##............."
      - "....##.............."
      - "...................."
      - "...................."
cell_m: 1.0
start: [3, 10]
goal: [17, 10]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
