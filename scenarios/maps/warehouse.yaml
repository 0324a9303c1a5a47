# The ROS map_server warehouse map (warehouse/map.yaml, 0.25 m cells, origin
# (-2, -1.5)); obstacles inflated by 0.25 m for a rover of that radius.
name: warehouse
description: "15 m x 10 m warehouse hall with shelf rows, ROS map, 0.25 m cells"
map:
  ros: warehouse/map.yaml
inflate_m: 0.25
start: [3, 36]    # COL,ROW: bottom-left corner of the hall
goal: [56, 3]     # top-right corner
