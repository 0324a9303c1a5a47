# Controller node parameters for IAPF driving an ArduPilot-style rover over MAVLink.
# The bridge sends velocity + yaw rate in MAV_FRAME_BODY_NED, so a negative forward
# speed reverses the rover as it does the direct one. Neither the field command nor the
# velocity-obstacle choice reverses with these settings (no backing off): with
# none.yaml instead, seeds 0-3 of demo_mavlink drove
# 32.2 / 31.4 / 31.1 / 28.9 m against 36.4 / 30.9 / 33.0 / 28.8 m with this file, one run
# each, inside the several-percent timing spread of a run: no clear gain, so it stays.
params:
  reverse: false
  avoidance: {backoff_fractions: []}
