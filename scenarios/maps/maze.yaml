# A perfect 10x10-room maze (tools/gen_maps.py, DFS carving, seed 7) stored as a
# MovingAI .map; the path is relative to this file.
name: maze
description: "21x21 cells of 1 m: seeded perfect maze, corner to corner"
map:
  movingai: movingai/maze.map
cell_m: 1.0
start: [1, 1]     # COL,ROW: top-left room
goal: [19, 19]    # bottom-right room
