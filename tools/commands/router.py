"""``antfield router``: run a Zenoh router, the one process per host that links hosts.

The session is :mod:`stack.transport.router`'s (the same ``--listen``, ``--connect``,
``--zenoh-config``, ``ZENOH_CONFIG`` and ``--cfg`` handling as every command, mode
``router``). ``--keys DIR --name SUBJECT`` makes every link TLS with mutual
authentication and a password, from a folder of ``antfield keys init``
(:mod:`stack.security.session`). ``--launch FILE`` adds the graph's access-control rules,
checked against each client's certificate, and ``--trust ROUTER`` names the linked
routers that may forward anything (:mod:`stack.launch.routers`). It prints where it
listens and each link that comes or goes, and runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
from pathlib import Path
from typing import Any

import zenoh

from stack.errors import ConfigError
from stack.launch.routers import router_access, router_policy
from stack.security.keys import load_keys
from stack.security.session import SessionSecurity
from stack.transport.config import HUB_ENDPOINT, add_transport_arguments, transport_config_from_args
from stack.transport.router import router_config, serve

EPILOG = f"""\
two hosts, A (10.0.0.1) and B (10.0.0.2), one router each:
  host A:  antfield router --listen tcp/0.0.0.0:7447
  host B:  antfield router --listen tcp/0.0.0.0:7447 --connect tcp/10.0.0.1:7447
Each host's nodes join their own router as clients and nothing else:
  host A:  antfield launch scenarios/launch/host_vehicle.yaml    (sensor_sim, rover)
  host B:  antfield launch scenarios/launch/host_station.yaml    (planner, controller, ...)
which place each node, in the launch file:  zenoh: {{mode: client, connect: [tcp/127.0.0.1:7447]}}
or by hand:  antfield node planner --mode client --connect tcp/127.0.0.1:7447 ...

Secured (TLS with client certificates, and passwords), with one key folder made once and
copied to both hosts:  antfield keys init runs/keys --name router_a --name router_b ...
  host A:  antfield router --keys runs/keys --name router_a --listen tcp/0.0.0.0:7447
  host B:  antfield router --keys runs/keys --name router_b --listen tcp/0.0.0.0:7447 \\
             --connect tcp/10.0.0.1:7447
  and launch each half with secure:=true keys:=runs/keys. Its access-control rules are
  the routers' (each sees its clients' certificates): add to both routers
  --launch scenarios/launch/host_vehicle.yaml --launch scenarios/launch/host_station.yaml
  and --trust router_b on A, --trust router_a on B.
Without --listen a router listens on {HUB_ENDPOINT} (this host only). See docs/routers.md.
"""


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "router",
        help="run a Zenoh router (one per host; nodes on the host join it as clients)",
        description="Run a Zenoh router until SIGINT/SIGTERM: it links this host's nodes "
        "with the routers it connects to or that connect to it.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_transport_arguments(p)
    p.add_argument("--keys", type=Path, metavar="DIR",
                   help="key folder of `antfield keys init`: every link TLS with mutual "
                   "authentication plus a password (tcp/ endpoints become tls/)")
    p.add_argument("--name", default="router", metavar="SUBJECT",
                   help="the subject whose certificate and password this router shows "
                   "(with --keys; default router)")
    p.add_argument("--launch", type=Path, action="append", default=[], metavar="FILE",
                   help="enforce the access-control rules of this launch file's graph on "
                   "every client (with --keys; repeatable: each host's half)")
    p.add_argument("--trust", action="append", default=[], metavar="ROUTER",
                   help="a router linked to this one (its subject), trusted to forward what "
                   "its own clients may send (with --launch; repeatable)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.mode not in (None, "router"):
        raise ConfigError(f"router --mode {args.mode}: a router's mode is router; leave "
                          "--mode out (nodes take --mode client)")
    args.mode = "router"
    tc = transport_config_from_args(args)
    conf: Any | None = None
    if (args.launch or args.trust) and args.keys is None:
        raise ConfigError("router --launch/--trust: access control needs --keys DIR (a "
                          "client is known by its certificate)")
    if args.trust and not args.launch:
        raise ConfigError("router --trust: give the graph's --launch FILE too")
    if args.keys is not None:
        sec = SessionSecurity(load_keys(args.keys))
        connect, listen = tc.endpoints()
        ours = tc.zenoh_config is None  # a file's own endpoints are left as it says
        tc = tc.model_copy(update={
            **({"connect": tuple(map(sec.endpoint, connect))}
               if ours or tc.connect is not None else {}),
            **({"listen": tuple(map(sec.endpoint, listen))}
               if ours or tc.listen is not None else {})})
        conf = sec.apply(router_config(tc), args.name)
        if args.launch:
            access = router_access(router_policy(args.launch), args.trust)
            try:
                conf.insert_json5("access_control", json.dumps(access))
            except zenoh.ZError as err:
                raise ConfigError(f"router --launch: Zenoh refused the rules: {err}") from None
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        serve(tc, lambda line: print(line, flush=True), stop, conf)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print("router stopped", flush=True)
    return 0
