# Host A of a two-machine graph (docs/routers.md): the vehicle's side, the sensor
# simulator (the clock master) and the rover, each a client of this host's router only.
# On host A:  antfield router --listen tcp/0.0.0.0:7447
#             antfield launch scenarios/launch/host_vehicle.yaml
# Its commands come from host_station.yaml's controller on host B, through the routers.
name: host_vehicle
description: "host A of two: sensor_sim and rover behind this host's router"
args:
  scenario: {default: scenarios/static_0.yaml, description: scenario to drive in}
  speed: {default: 4, description: real-time factor of the simulation clock}
  seed: {default: 0, description: seed of the world}
  router: {default: "tcp/127.0.0.1:7447", description: "this host's router"}
  secure: {default: false, description: "TLS with mutual authentication and passwords on every link"}
  keys: {default: runs/keys, description: "key folder made by `antfield keys init DIR` (secure:=true)"}
namespace: demo
use_sim_time: true
speed: $(arg speed)
zenoh: {mode: client, connect: ["$(arg router)"]}  # the launcher's hub joins the router too
# secure:=true: TLS, passwords, and the access-control rules in the routers
# (antfield router --keys DIR --launch host_vehicle.yaml --launch host_station.yaml
#  --trust router_b ...; docs/routers.md)
security: {enabled: $(arg secure), keys: $(arg keys)}
nodes:
  - name: sensor_sim
    type: sensor_sim
    params: {scenario: $(arg scenario), seed: $(arg seed)}
    required: true
    optional_inputs: [path]           # from the planner, on the other host
    zenoh: {mode: client, connect: ["$(arg router)"]}
  - name: rover
    type: rover
    params: {scenario: $(arg scenario)}
    required: true
    optional_inputs: [cmd_vel]        # from the controller, on the other host
    zenoh: {mode: client, connect: ["$(arg router)"]}
