"""MAVLink 2 signing against ArduPilot Rover SITL (skipped without a SITL binary).

SITL's first serial port (``--serial0``, the tests' link) is ArduPilot's channel 0,
which it treats as secure (USB on a board) and where it takes unsigned frames even once
it has a key; a second port, ``--serial1`` here, is an ordinary channel. The test:

- before a key, the second channel takes an unsigned command;
- :meth:`MavlinkLink.setup_signing` over channel 0 gives SITL the key: from then on SITL
  signs every frame (the link, now verifying, keeps the vehicle and drops nothing);
- on the second channel an unsigned command and one signed with a wrong key go
  unanswered (and the wrong-key link drops SITL's frames as badly signed), while a link
  with the key is obeyed.
"""

from __future__ import annotations

import socket

import pytest

from stack.vehicle.mavlink_link import CommandTimeout, LinkConfig, MavlinkLink
from stack.vehicle.signing import signing_key_from_text
from tests.helpers.procs import free_port, wait_until
from tests.helpers.sitl import require_sitl, start_sitl

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

KEY = signing_key_from_text("antfield SITL signing test")
WRONG_KEY = signing_key_from_text("not SITL's key")


def second_channel(port: int, key: bytes | None) -> MavlinkLink:
    return MavlinkLink(LinkConfig(url=f"udpin:127.0.0.1:{port}", signing_key=key,
                                  command_timeout_s=0.5, command_retries=2)).start()


def test_sitl_signs_once_keyed_and_refuses_unsigned_commands_on_other_channels() -> None:
    require_sitl("rover-skid")
    port = free_port(socket.SOCK_DGRAM)
    frames: list[bytes] = []
    with start_sitl("rover-skid", speedup=5,
                    extra=("--serial1", f"udpclient:127.0.0.1:{port}")) as sitl, \
            MavlinkLink(LinkConfig(url=sitl.url)) as link:
        link.wait_heartbeat(10)
        other = second_channel(port, None)
        try:
            other.wait_heartbeat(10)
            other.set_mode("HOLD")  # no key yet: unsigned commands are obeyed
        finally:
            other.close()

        link.setup_signing(KEY)
        assert link.signed

        def on_raw(direction: str, data: bytes, _t: float) -> None:
            if direction == "rx":
                frames.append(data)

        link.add_raw_hook(on_raw)
        n = link.stats().rx_messages
        wait_until(lambda: link.stats().rx_messages > n + 20, 10)
        assert frames and all(f[0] == 0xFD and f[2] & 0x01 for f in frames[-20:]), \
            "SITL's frames are not signed"
        s = link.stats()
        assert s.unsigned_dropped == 0 and s.bad_signature_dropped == 0, s
        assert link.link_ok

        for key in (None, WRONG_KEY):
            other = second_channel(port, key)
            try:
                if key is None:
                    other.wait_heartbeat(10)
                else:  # SITL's frames, signed with its key, fail this link's check
                    wait_until(lambda o=other: o.stats().bad_signature_dropped > 5, 10)
                with pytest.raises(CommandTimeout):
                    other.set_mode("MANUAL")
            finally:
                other.close()
        keyed = second_channel(port, KEY)
        try:
            keyed.wait_heartbeat(10)
            keyed.set_mode("MANUAL")
            wait_until(lambda: keyed.snapshot().mode_name == "MANUAL", 10)
        finally:
            keyed.close()
