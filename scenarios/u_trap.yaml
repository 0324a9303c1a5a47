# Paper Table 2: the U trap (maps/u_trap.yaml), no global planner: the only sub-goal is
# the goal, so every local planner starts with the same straight-line pull into the U.
name: u_trap
description: "Table 2: U-shaped trap, no global planner; DWA, APF and IAPF compared"
map: {scenario: maps/u_trap.yaml}
start: [2, 10]   # COL,ROW, as in maps/u_trap.yaml
goal: [17, 10]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0}
