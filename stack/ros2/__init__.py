"""ROS 2 on rmw_zenoh: the boundary between antfield's graph and ROS 2 nodes.

- :mod:`stack.ros2.names`: rmw_zenoh's key expressions, liveliness tokens, QoS strings
  (pure);
- :mod:`stack.ros2.convert`: antfield messages <-> ROS 2 Jazzy messages, CDR and RIHS01
  hashes through rosbags (pure);
- :mod:`stack.ros2.attachment`: the per-sample attachment, with Zenoh's serializer;
- :mod:`stack.ros2.participant`: one ROS 2 participant (session, node, endpoints) on Zenoh;
- :mod:`stack.ros2.export`: an antfield recording as a rosbag2 MCAP.

It sits between the nodes and the I/O libraries (``docs/architecture.md``): the bridge
node (:mod:`stack.nodes.ros2_bridge`) uses it, and the exporter reads recordings with
:mod:`stack.recording`.
"""
