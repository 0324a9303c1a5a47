# Paper Table 3, 0 added obstacles: map1 (maps/map1.yaml) driven by IACO-IAPF by default.
name: static_0
description: "Table 3: map1 with no obstacle added after planning"
map: {scenario: maps/map1.yaml}
start: [0, 19]   # COL,ROW, as in maps/map1.yaml
goal: [19, 0]
planner: {name: iaco_paper}   # the paper's IACO, as its experiment used it
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0, on_collision: continue}
