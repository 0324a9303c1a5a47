# The demo graph driving through MAVLink: the simulated ArduPilot-like rover speaks
# MAVLink 2 over loopback UDP and the vehicle bridge turns the controller's commands
# into GUIDED velocity setpoints and the rover's telemetry into odometry. Same nodes as
# demo.yaml (sensor_sim, planner iaco, controller iapf) with mavlink_rover +
# vehicle_bridge in place of the direct rover. The rover's true pose goes to sim/truth
# only; the graph sees the vehicle through the bridge's odom.
# The MAVLink link is signed (MAVLink 2 signing, docs/mavlink.md#trust): with
# signing_key:=DIR/mavlink.key (antfield keys init DIR) both ends use that key; without
# one they share a run-local key, runs/keys/mavlink.key (mode 0600, gitignored with the
# recordings), which the first of the two to start makes and later demos reuse.
# key_dir:="" (and no signing_key) runs the link unsigned.
name: demo_mavlink
description: "map1 with moving obstacles, IACO + IAPF, driven through MAVLink"
args:
  scenario: {default: scenarios/dynamic.yaml, description: scenario to drive in}
  speed: {default: 4, description: real-time factor of the clock and the rover}
  mavlink_port: {default: 14550, description: loopback UDP port between rover and bridge}
  signing_key: {default: "", description: "MAVLink 2 key file of both ends (antfield keys init DIR writes DIR/mavlink.key); empty: the run-local key in key_dir"}
  key_dir: {default: runs/keys, description: "folder of the run-local key (made on first use) when signing_key is empty; empty too: unsigned"}
  mission: {default: false, description: "true: upload the path and run AUTO (no local planner)"}
  planner: {default: iaco_paper, description: "global planner by name (default: the paper's IACO, as the scenarios of its experiments use it)"}
  controller: {default: iapf, description: local planner by name}
  controller_params:
    default: scenarios/params/none.yaml
    description: "controller node parameters file (default none: the scenario's own, as demo.yaml and the one-process run)"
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
  - name: mavlink_rover
    type: mavlink_rover
    params:
      scenario: $(arg scenario)
      url: udpout:127.0.0.1:$(arg mavlink_port)
      estimate_delay_s: 1.0
      signing_key_file: $(arg signing_key)
      run_key_dir: $(arg key_dir)
    required: true
  - name: vehicle_bridge
    type: vehicle_bridge
    params:
      scenario: $(arg scenario)
      url: udpin:127.0.0.1:$(arg mavlink_port)
      signing_key_file: $(arg signing_key)
      run_key_dir: $(arg key_dir)
      mission: $(arg mission)
      # odometry at the direct rover's 50 Hz (ArduPilot Rover's loop rate): at 20 Hz the
      # controller drove on poses 45 ms old on average instead of 12 ms
      telemetry_rate_hz: 50
    required: true
  - name: planner
    type: planner
    params: {planner: $(arg planner), scenario: $(arg scenario), seed: $(arg seed)}
  - name: controller
    type: controller
    # a stall (LocalMinimum, NoProgress) asks the planner for a new path from where the
    # rover is, up to three times, before the mission fails (as in demo.yaml)
    params: {controller: $(arg controller), scenario: $(arg scenario), max_replans: 3}
    params_file: $(arg controller_params)
    respawn: {policy: on-failure, max_restarts: 3, delay_s: 0.2}
    realtime: $(arg controller_priority)  # as in demo.yaml
record:
  path: runs/{name}-{time}.mcap
