# The main demo (`make demo`): sensor simulator, direct-mode rover, IACO planner and
# IAPF controller, each its own process on Zenoh, on map1 with five moving obstacles,
# at a real-time factor of 4 until the goal is reached. The recording issue adds the
# recorder through the record: section; demo_mavlink.yaml swaps the rover for MAVLink.
name: demo
description: "map1 with moving obstacles, IACO + IAPF, direct-mode rover"
args:
  scenario: {default: scenarios/dynamic.yaml, description: scenario to drive in}
  speed: {default: 4, description: real-time factor of the simulation clock}
  planner: {default: iaco_paper, description: "global planner by name (default: the paper's IACO, as the scenarios of its experiments use it)"}
  controller: {default: iapf, description: local planner by name}
  seed: {default: 0, description: seed of the planner and the world}
  controller_priority: {default: 50, description: "SCHED_FIFO priority of the controller (0: normal scheduling)"}
  sim_priority: {default: 40, description: "SCHED_FIFO priority of the sensor simulator, below the controller (0: normal scheduling)"}
namespace: demo
use_sim_time: true
speed: $(arg speed)
nodes:
  - name: sensor_sim
    type: sensor_sim
    params: {scenario: $(arg scenario), seed: $(arg seed)}
    required: true
    # its scans set the controller's ticks: a scan published late stretches a control
    # period, so the sensor stand-in runs ahead of the planner's searches too
    realtime: $(arg sim_priority)
  - name: rover
    type: rover
    params: {scenario: $(arg scenario)}
    required: true
  - name: planner
    type: planner
    params: {planner: $(arg planner), scenario: $(arg scenario), seed: $(arg seed)}
  - name: controller
    type: controller
    # a stall (LocalMinimum, NoProgress) asks the planner for a new path from where the
    # rover is, up to three times, before the mission fails
    params: {controller: $(arg controller), scenario: $(arg scenario), max_replans: 3}
    respawn: {policy: on-failure, max_restarts: 3, delay_s: 0.2}
    # its period is what the rover feels: scheduled ahead of every other process (as
    # ros2_control runs its loop), where permitted; otherwise a warning and normal priority
    realtime: $(arg controller_priority)
record:
  path: runs/{name}-{time}.mcap
