# The paper's dynamic experiment: map1 plus five discs crossing the IACO path (seed 0).
# m1-m4 shuttle across the path on straight legs that stay clear of the static cells
# (each leg runs from the path point along the path's normal until the disc would touch
# a cell); m5 sweeps the free row 7 (y = 12.5 m) across the diagonal. A seeded run adds
# U(0, 20 s) to every start delay, so the 30 runs of `bench paper --dynamic` meet the
# obstacles at different phases; the LiDAR noise and the ant planners take the same seed.
name: dynamic
description: "map1 with five moving obstacles crossing the global path"
map: {scenario: maps/map1.yaml}
start: [0, 19]
goal: [19, 0]
world:
  start_delay_jitter_s: 20
  moving:
    - {id: m1, radius_m: 0.35, waypoints: [[4.42, 8.51], [7.5, 5.1]], speed_m_s: 0.3}
    - {id: m2, radius_m: 0.35, waypoints: [[8.4, 10.82], [10.58, 8.4]], speed_m_s: 0.25}
    - {id: m3, radius_m: 0.35, waypoints: [[11.98, 13.57], [13.02, 12.42]], speed_m_s: 0.2}
    - {id: m4, radius_m: 0.35, waypoints: [[14.43, 17.59], [15.59, 17.01]], speed_m_s: 0.15}
    - {id: m5, radius_m: 0.35, waypoints: [[3.0, 12.5], [14.4, 12.5]], speed_m_s: 0.4}
lidar: {beams: 360, range_max_m: 8, noise_std_m: 0.01}
planner: {name: iaco_paper}   # the paper's IACO, as its experiment used it
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 200, seed: 0, on_collision: continue}
