# Paper Table 3, 3 added obstacles ON the IACO path of map1 for seed 0 (see static_1.yaml):
# [5,13], [9,9] and [13,5] (COL,ROW), about 5.6 m apart along the long diagonal leg,
# each with no blocked 8-neighbour (each alone lengthens the strict-rule A* path by
# 0.59-1.17 m). They appear at t=0, unknown to the planner.
name: static_3
description: "Table 3: map1 with 3 obstacles added on the IACO path after planning"
map: {scenario: maps/map1.yaml}
start: [0, 19]
goal: [19, 0]
world:
  added:
    - {id: added_1, t_appear_s: 0, cells: [[5, 13]]}
    - {id: added_2, t_appear_s: 0, cells: [[9, 9]]}
    - {id: added_3, t_appear_s: 0, cells: [[13, 5]]}
planner: {name: iaco_paper}   # the paper's IACO, as its experiment used it
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0, on_collision: continue}
