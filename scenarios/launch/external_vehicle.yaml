# The demo graph against a real MAVLink vehicle (or an autopilot's own simulator): no
# simulated rover. The vehicle bridge connects to vehicle_url, places the vehicle's
# local (EKF) origin at the map pose `origin` (default: the scenario's start, yaw 0 =
# map +y is north), and the sensor simulator takes the vehicle's pose from the
# bridge's odometry. Wall time by default: a real vehicle cannot run faster than real
# time. vehicle_clock:=true runs the whole graph on the vehicle's own clock instead (the
# bridge publishes it on clock, the sensor simulator follows it): ArduPilot's SITL started
# with --speedup N then runs the graph N times faster than wall time, as a valid run.
#   antfield launch scenarios/launch/external_vehicle.yaml vehicle_url:=udpin:127.0.0.1:14550 origin:=X,Y,YAW
name: external_vehicle
description: "planner + controller + simulated sensors driving an external MAVLink vehicle"
args:
  scenario: {default: scenarios/dynamic.yaml, description: "map, goal and world of the run"}
  vehicle_url: {default: "udpin:127.0.0.1:14550", description: pymavlink URL of the vehicle}
  origin: {default: "", description: "map pose X,Y,YAW of the vehicle's local origin; empty: the scenario's start"}
  target_system: {default: 1, description: "MAVLink system id of the vehicle (0 = first heard)"}
  signing_key: {default: "", description: "MAVLink 2 signing key (64 hex digits or a passphrase); empty: signing_key_file, else unsigned"}
  signing_key_file: {default: "", description: "MAVLink 2 key file (antfield keys init DIR writes DIR/mavlink.key; the vehicle needs the same key, SETUP_SIGNING)"}
  insecure: {default: false, description: "true: allow an unsigned link to a vehicle_url beyond this machine (anyone there can then pose as the vehicle)"}
  mission: {default: false, description: "true: upload the path and run AUTO (held while the controller yields to a moving obstacle)"}
  mission_speed: {default: 0.5, description: "AUTO speed, m/s (DO_CHANGE_SPEED; the scenario rover's top speed, not the vehicle's WP_SPEED)"}
  arm_timeout_s:
    default: 90
    description: "how long arming is retried, in the vehicle's time when it runs faster than real time (ArduPilot arms once its EKF uses GPS, ~41 s after boot)"
  vehicle_clock:
    default: false
    description: "true: the graph runs on the vehicle's clock (a SITL at --speedup N runs it N times faster); false: wall time"
  seed: {default: 0, description: "seed of the planner and the world (moving obstacles, LiDAR noise)"}
  telemetry_rate_hz: {default: 20, description: "odometry rate asked of the vehicle (its time; ArduPilot grants at most 40 Hz at SCHED_LOOP_RATE 50)"}
namespace: vehicle
use_sim_time: $(arg vehicle_clock)
speed: 1
nodes:
  - name: sensor_sim
    type: sensor_sim
    params: {scenario: $(arg scenario), seed: $(arg seed), speed: 1, follow_clock: $(arg vehicle_clock)}
    required: true
  - name: vehicle_bridge
    type: vehicle_bridge
    params:
      url: $(arg vehicle_url)
      origin: $(arg origin)
      scenario: $(arg scenario)
      target_system: $(arg target_system)
      signing_key: $(arg signing_key)
      signing_key_file: $(arg signing_key_file)
      insecure: $(arg insecure)
      mission: $(arg mission)
      mission_speed_m_s: $(arg mission_speed)
      connect_timeout_s: 30
      arm_timeout_s: $(arg arm_timeout_s)
      clock_master: $(arg vehicle_clock)
      telemetry_rate_hz: $(arg telemetry_rate_hz)
    required: true
  - name: planner
    type: planner
    params: {planner: iaco_paper, scenario: $(arg scenario), seed: $(arg seed)}
  - name: controller
    type: controller
    params: {controller: iapf, scenario: $(arg scenario)}
    respawn: {policy: on-failure, max_restarts: 3}
record:
  path: runs/{name}-{time}.mcap
