# Table 1 Map1: random 20x20 map, 25% obstacles. tools/gen_maps.py picked the
# seed in 0..199 whose 8-neighbour strict-rule shortest path over the free diagonal is
# closest to the paper's A* ratio 1.087: here 28.63 m vs 26.87 m.
name: map1
description: "Paper Table 1 Map1: 20x20 cells of 1 m, 25% obstacles, seeded"
map:
  random: {rows: 20, cols: 20, density: 0.25, seed: 63}
cell_m: 1.0
start: [0, 19]    # COL,ROW: bottom-left
goal: [19, 0]    # top-right
