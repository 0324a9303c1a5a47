# Table 1 Map2: random 30x30 map, 30% obstacles. tools/gen_maps.py picked the
# seed in 0..199 whose 8-neighbour strict-rule shortest path over the free diagonal is
# closest to the paper's A* ratio 1.114: here 47.46 m vs 41.01 m.
name: map2
description: "Paper Table 1 Map2: 30x30 cells of 1 m, 30% obstacles, seeded"
map:
  random: {rows: 30, cols: 30, density: 0.3, seed: 123}
cell_m: 1.0
start: [0, 29]    # COL,ROW: bottom-left
goal: [29, 0]    # top-right
