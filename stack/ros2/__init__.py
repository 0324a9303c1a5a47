"""ROS 2 on rmw_zenoh: the boundary between antfield's graph and ROS 2 nodes.

- :mod:`stack.ros2.names`: rmw_zenoh's key expressions, liveliness tokens, QoS strings
  (pure);
- :mod:`stack.ros2.convert`: antfield messages <-> ROS 2 Jazzy messages, CDR and RIHS01
  hashes through rosbags (pure);
- :mod:`stack.ros2.attachment`: the per-sample attachment, with Zenoh's serializer;
- :mod:`stack.ros2.participant`: one ROS 2 participant (session, node, endpoints) on Zenoh;
- :mod:`stack.ros2.export`: an antfield recording as a rosbag2 MCAP.

Its modules sit on two layers (``docs/architecture.md``): ``names`` and ``convert`` just
above :mod:`stack.messages`, so the recorder's encoders may call
:func:`stack.ros2.convert.bus_to_ros2`; ``attachment``, ``participant`` and ``export``
above the I/O libraries, for the bridge node (:mod:`stack.nodes.ros2_bridge`) and the
exporter, which reads recordings with :mod:`stack.recording`.
"""
