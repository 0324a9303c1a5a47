# The main demo with security on (docs/security.md): every session of the graph is a
# mutually authenticated TLS link with a certificate and a password per node, and
# Zenoh's access control, generated from this graph, lets each node publish only its
# outputs and subscribe only to its inputs; the recorder and the tools only read.
# Make the keys once (the CA, one certificate and one password per node, files 0600):
#   antfield keys init runs/keys --launch scenarios/launch/demo_secure.yaml
# then: antfield launch scenarios/launch/demo_secure.yaml   (or keys:=DIR)
name: demo_secure
description: "the demo, with TLS mutual authentication, passwords and access control"
include:
  - {file: $(dirname)/demo.yaml, args: {scenario: $(arg scenario), speed: $(arg speed),
                                        seed: $(arg seed)}}
args:
  keys: {default: runs/keys, description: "key folder made by `antfield keys init DIR`"}
  scenario: {default: scenarios/dynamic.yaml, description: scenario to drive in}
  speed: {default: 4, description: real-time factor of the simulation clock}
  seed: {default: 0, description: seed of the planner and the world}
namespace: demo
use_sim_time: true
speed: $(arg speed)
security:
  enabled: true
  keys: $(arg keys)
  tls: true
  usrpwd: true
  access_control: true
record:
  path: runs/{name}-{time}.mcap
