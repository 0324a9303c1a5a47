# The demo's graph split over two hosts, each with its own Zenoh router (docs/routers.md):
# host A (the vehicle) runs the sensor simulator and the rover (host_vehicle.yaml), host B
# (the ground station) the planner, the controller and the recorder (host_station.yaml).
# Every node is a client of its own host's router and of nothing else; the routers link
# the hosts. On two machines each host launches its own file; this one runs both halves
# from one launcher, on one machine (both routers on loopback, ports 7450 and 7451):
#   antfield router --listen tcp/127.0.0.1:7450 &
#   antfield router --listen tcp/127.0.0.1:7451 --connect tcp/127.0.0.1:7450 &
#   antfield launch scenarios/launch/two_hosts.yaml
# With secure:=true every link (the routers' too) is TLS with mutual authentication and a
# password, and the routers enforce the graph's access-control rules on their clients:
#   antfield keys init runs/keys --launch scenarios/launch/two_hosts.yaml \
#       --name router_a --name router_b
# and give router A  --keys runs/keys --name router_a --launch THIS_FILE --trust router_b
# (router B the same with router_b, --trust router_a): docs/routers.md.
name: two_hosts
description: "the demo over two routers: sensor_sim and rover behind A, planner, controller and recorder behind B"
args:
  scenario: {default: scenarios/static_0.yaml, description: scenario to drive in}
  speed: {default: 4, description: real-time factor of the simulation clock}
  planner: {default: astar, description: global planner by name}
  controller: {default: iapf, description: local planner by name}
  seed: {default: 0, description: seed of the planner and the world}
  router_a: {default: "tcp/127.0.0.1:7450", description: "host A's router (the vehicle's)"}
  router_b: {default: "tcp/127.0.0.1:7451", description: "host B's router (the launcher's)"}
  secure: {default: false, description: "TLS with mutual authentication and passwords on every link"}
  keys: {default: runs/keys, description: "key folder made by `antfield keys init DIR` (secure:=true)"}
namespace: demo
use_sim_time: true
speed: $(arg speed)
# the launcher's hub runs on host B: it joins B's router (the mission monitor hears the graph)
zenoh: {mode: client, connect: ["$(arg router_b)"]}
security: {enabled: $(arg secure), keys: $(arg keys)}
include:   # each host's nodes, as each host would launch them (host_vehicle, host_station)
  - {file: $(dirname)/host_vehicle.yaml, args: {scenario: $(arg scenario), speed: $(arg speed),
                                               seed: $(arg seed), router: $(arg router_a)}}
  - {file: $(dirname)/host_station.yaml, args: {scenario: $(arg scenario), seed: $(arg seed),
                                               planner: $(arg planner),
                                               controller: $(arg controller),
                                               router: $(arg router_b)}}
record:
  path: runs/{name}-{time}.mcap
  zenoh: {mode: client, connect: ["$(arg router_b)"]}
