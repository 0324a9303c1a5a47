# Structured indoor map: three rooms above a hall, joined by one-cell doors.
# Start in the hall, goal in the middle room, reachable only through a side room
# (hall -> left door -> left room -> door -> middle room, or the right-hand way).
name: rooms
description: "20x20 cells of 1 m: three rooms with doors above a hall with a table"
map:
  cells:
    rows_text:
      - "......#......#......"
      - "......#......#......"
      - "......#......#......"
      - ".............#......"
      - "......#......#.###.."
      - "......#......#.###.."
      - "......#......#......"
      - "......#......#......"
      - "......#............."
      - "......#......#......"
      - "......#......#......"
      - "......#......#......"
      - "##.##############.##"
      - "...................."
      - "...................."
      - "........####........"
      - "........####........"
      - "...................."
      - "...................."
      - "...................."
cell_m: 1.0
start: [1, 18]   # COL,ROW: hall, bottom-left
goal: [9, 1]     # middle room, top
