"""``antfield export --profile ros2 IN.mcap [IN2.mcap ...] OUT.mcap``: a recording as a
rosbag2 MCAP (``ros2 bag play OUT.mcap``, ``ros2 bag info OUT.mcap``)."""

from __future__ import annotations

import argparse
from typing import Any

PROFILES = ("ros2",)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "export",
        help="convert a recording to another ecosystem's format (ros2: a rosbag2 MCAP)",
        description="Convert an antfield recording (one file, or the split files of one "
        "recording) to an MCAP that rosbag2 reads: profile ros2, ros2msg schemas, CDR "
        "messages, the standard types (/map, /scan, /odom, /plan, /cmd_vel, /clock, /tf, "
        "/goal_pose) and every other topic as std_msgs/msg/String carrying its JSON. "
        "See docs/ros2.md.",
    )
    p.add_argument("--profile", required=True, choices=PROFILES, help="output profile")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="input recording(s), then the output .mcap")
    p.add_argument("--namespace", help="graph namespace to export (default: the only one)")
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from stack.errors import ConfigError
    from stack.ros2.export import export_ros2

    if len(args.files) < 2:
        raise ConfigError("export: give the input recording(s) and then the output .mcap")
    *inputs, output = args.files
    summary = export_ros2(inputs, output, namespace=args.namespace, overwrite=args.force)
    for line in summary.lines():
        print(line)
    return 0
