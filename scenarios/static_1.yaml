# Paper Table 3, 1 added obstacle. The cell lies ON the IACO path of map1 for seed 0
# (nodes COL,ROW [0,19] [4,13] [14,4] [15,2] [19,0], 27.37 m): it is the middle of the
# long diagonal leg, with no blocked 8-neighbour, so the rover can pass it on either
# side (blocking it lengthens the strict-rule A* path by 0.59 m). It appears at t=0 and
# is unknown to the planner: both IACO and A* plan on the static map.
name: static_1
description: "Table 3: map1 with 1 obstacle added on the IACO path after planning"
map: {scenario: maps/map1.yaml}
start: [0, 19]
goal: [19, 0]
world:
  added:
    - {id: added_1, t_appear_s: 0, cells: [[9, 9]]}
planner: {name: iaco_paper}   # the paper's IACO, as its experiment used it
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0, on_collision: continue}
