# Host B of a two-machine graph (docs/routers.md): the station's side, the planner, the
# controller and the recorder, each a client of this host's router only.
# On host B:  antfield router --listen tcp/0.0.0.0:7447 --connect tcp/HOST_A:7447
#             antfield launch scenarios/launch/host_station.yaml
# Map, goal, scans, odometry and the clock come from host_vehicle.yaml's nodes on host A.
name: host_station
description: "host B of two: planner, controller and recorder behind this host's router"
args:
  scenario: {default: scenarios/static_0.yaml, description: scenario to drive in}
  planner: {default: astar, description: global planner by name}
  controller: {default: iapf, description: local planner by name}
  seed: {default: 0, description: seed of the planner}
  router: {default: "tcp/127.0.0.1:7447", description: "this host's router"}
  secure: {default: false, description: "TLS with mutual authentication and passwords on every link"}
  keys: {default: runs/keys, description: "key folder made by `antfield keys init DIR` (secure:=true)"}
namespace: demo
use_sim_time: true
zenoh: {mode: client, connect: ["$(arg router)"]}  # the launcher's hub joins the router too
# secure:=true: TLS, passwords, and the access-control rules in the routers
# (antfield router --keys DIR --launch host_vehicle.yaml --launch host_station.yaml
#  --trust router_a ...; docs/routers.md)
security: {enabled: $(arg secure), keys: $(arg keys)}
nodes:
  - name: planner
    type: planner
    params: {planner: $(arg planner), scenario: $(arg scenario), seed: $(arg seed)}
    optional_inputs: [map, odom, goal]     # from the other host
    zenoh: {mode: client, connect: ["$(arg router)"]}
  - name: controller
    type: controller
    params: {controller: $(arg controller), scenario: $(arg scenario), max_replans: 3}
    respawn: {policy: on-failure, max_restarts: 3, delay_s: 0.2}
    optional_inputs: [scan, odom, goal]    # from the other host
    zenoh: {mode: client, connect: ["$(arg router)"]}
record:
  path: runs/{name}-{time}.mcap
  zenoh: {mode: client, connect: ["$(arg router)"]}
