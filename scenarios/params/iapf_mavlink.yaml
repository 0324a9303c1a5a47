# Controller node parameters for IAPF driving an ArduPilot-style rover over MAVLink.
# The rover drives toward the direction of a velocity setpoint, so a backing command
# makes it turn round instead: no reversing, no backing off from moving obstacles.
params:
  reverse: false
  tracking: {backoff_fractions: []}
