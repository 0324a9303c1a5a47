# The demo (demo.yaml's graph: sensor simulator, direct-mode rover, IACO planner, IAPF
# controller) with the ROS 2 bridge on: a ROS 2 node started with rmw_zenoh on this
# machine sees /map, /scan, /odom, /tf, /plan, /cmd_vel and /clock, and rviz2's
# "2D Goal Pose" (/goal_pose) sets the goal. The hub is the launcher's default,
# tcp/127.0.0.1:7447, where rmw_zenoh's router (rmw_zenohd) listens: run this instead of
# rmw_zenohd, or stop rmw_zenohd first (the port is taken otherwise). See docs/ros2.md.
name: demo_ros2
description: "the demo with the ROS 2 bridge (rmw_zenoh) on the hub tcp/127.0.0.1:7447"
args:
  scenario: {default: scenarios/dynamic.yaml, description: scenario to drive in}
  speed: {default: 1, description: "real-time factor of the simulation clock (ROS 2 tools follow /clock)"}
  planner: {default: iaco_paper, description: "global planner by name (default: the paper's IACO, as the scenarios of its experiments use it)"}
  controller: {default: iapf, description: local planner by name}
  seed: {default: 0, description: seed of the planner and the world}
  scenario_goal: {default: true, description: "drive to the scenario's goal at start (false: wait for a /goal_pose)"}
  domain_id: {default: 0, description: ROS_DOMAIN_ID of the bridge}
  teleop: {default: false, description: "let a ROS 2 /cmd_vel drive the rover (with the controller also driving: leave false unless it is idle)"}
namespace: demo
use_sim_time: true
speed: $(arg speed)
nodes:
  - name: sensor_sim
    type: sensor_sim
    params: {scenario: $(arg scenario), seed: $(arg seed), publish_goal: $(arg scenario_goal)}
    required: true
  - name: rover
    type: rover
    params: {scenario: $(arg scenario)}
    required: true
  - name: planner
    type: planner
    params: {planner: $(arg planner), scenario: $(arg scenario), seed: $(arg seed)}
  - name: controller
    type: controller
    params: {controller: $(arg controller), scenario: $(arg scenario), max_replans: 3}
    respawn: {policy: on-failure, max_restarts: 3, delay_s: 0.2}
  - name: ros2_bridge
    type: ros2_bridge
    params: {domain_id: $(arg domain_id), teleop: $(arg teleop), scenario: $(arg scenario)}
    respawn: {policy: on-failure, max_restarts: 3, delay_s: 0.2}
record:
  path: runs/{name}-{time}.mcap
