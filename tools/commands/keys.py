"""``antfield keys init DIR`` / ``antfield keys show DIR``: a graph's key folder.

``init`` creates (or completes) the folder :mod:`stack.security.keys` describes: a CA,
one certificate (common name = the subject) and one password per subject, every file
0600; the subjects are the nodes of each ``--launch`` file plus the launcher's own
(``launch``, ``recorder``, ``tools``, and ``foxglove_bridge`` for ``foxglove: true``) and
any ``--name``. It also writes ``tools.json5``, the read-only tools' Zenoh configuration
(``antfield topic echo scan --zenoh-config DIR/tools.json5``), and the MAVLink 2 signing
key ``mavlink.key`` (:func:`stack.vehicle.signing.write_signing_key`). ``show`` lists
the subjects, file modes and certificate fingerprints, never a key or a password.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from stack.launch.sessions import FOXGLOVE
from stack.launch.spec import load_launch, parse_overrides
from stack.security.acl import LAUNCHER, RECORDER, TOOLS
from stack.security.keys import describe, init_keys, load_keys
from stack.security.session import write_tool_config
from stack.transport.config import HUB_ENDPOINT
from stack.vehicle.signing import KEY_FILE_NAME, write_signing_key

TOOLS_CONFIG = "tools.json5"


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "keys",
        help="create or list a secured graph's CA, certificates and passwords",
        description="Keys for a launch file's security: section (docs/security.md).",
        epilog="Example: antfield keys init runs/keys --launch scenarios/launch/demo_secure.yaml",
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    init = verbs.add_parser("init", help="create the CA and one certificate and password per "
                            "subject (adds missing subjects to an existing folder)")
    init.add_argument("dir", type=Path, help="key folder (created mode 0700)")
    init.add_argument("--launch", type=Path, action="append", default=[], metavar="FILE",
                      help="a launch file whose nodes get keys (repeatable)")
    init.add_argument("--name", action="append", default=[], metavar="SUBJECT",
                      help="one more subject, e.g. a node started by hand (repeatable)")
    init.add_argument("--hub", default=HUB_ENDPOINT, metavar="ENDPOINT",
                      help=f"the hub the tools' configuration connects to (default "
                      f"{HUB_ENDPOINT}, as tls/)")
    init.set_defaults(func=run_init)
    show = verbs.add_parser("show", help="list the subjects and files (no secret is printed)")
    show.add_argument("dir", type=Path, help="key folder")
    show.set_defaults(func=run_show)


def subjects_of(launch_files: list[Path], names: list[str]) -> list[str]:
    """The subjects a folder needs for these launch files and names (stable order)."""
    out = [LAUNCHER, RECORDER, TOOLS]
    for f in launch_files:
        launch = load_launch(f, parse_overrides([]))
        out += [n.name for n in launch.spec.nodes]
        if launch.spec.foxglove:
            out.append(FOXGLOVE)
    return list(dict.fromkeys([*out, *names]))


def run_init(args: argparse.Namespace) -> int:
    folder = init_keys(args.dir, subjects_of(args.launch, args.name))
    write_tool_config(folder, TOOLS, args.hub, args.dir / TOOLS_CONFIG)
    signing = args.dir / KEY_FILE_NAME
    made = "kept" if signing.exists() else "wrote"
    if not signing.exists():
        write_signing_key(args.dir)
    for line in describe(folder):
        print(line)
    print(f"  tools' Zenoh configuration {args.dir / TOOLS_CONFIG}; {made} the MAVLink "
          f"signing key {signing}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    folder = load_keys(args.dir)
    for line in describe(folder):
        print(line)
    for extra in (TOOLS_CONFIG, KEY_FILE_NAME):
        p = args.dir / extra
        state = f"present, mode {oct(p.stat().st_mode & 0o777)[2:]}" if p.exists() else "absent"
        print(f"  {extra}: {state}")
    return 0
