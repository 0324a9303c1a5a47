"""A session's security settings in Zenoh's own configuration keys (zenoh 1.x):

- TLS with mutual authentication, ``transport/link/tls``: ``root_ca_certificate`` (the
  graph's CA), ``enable_mtls: true``, the subject's certificate and key for both
  ``listen_*`` and ``connect_*`` (a peer both accepts and opens links), and
  ``verify_name_on_connect: false``: a peer reaches the others at the endpoints they
  gossip, so the name to check is not known in advance; the CA signature and the common
  name (which access control matches) are what identify a session;
- user-password authentication, ``transport/auth/usrpwd``: ``user``, ``password`` and
  the ``dictionary_file`` of every user it accepts (:data:`stack.security.keys.USERS`);
- ``access_control``: :meth:`stack.security.acl.AccessPolicy.to_zenoh`.

Endpoints of a secured graph are ``tls/HOST:PORT`` (:func:`secure_endpoint`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from stack.errors import ConfigError
from stack.security.acl import AccessPolicy
from stack.security.keys import KeyFolder


def secure_endpoint(endpoint: str) -> str:
    """``tcp/H:P`` -> ``tls/H:P``; another scheme (``tls/``, ``quic/``) unchanged."""
    return "tls/" + endpoint[4:] if endpoint.startswith("tcp/") else endpoint


def _insert(conf: Any, key: str, value: Any) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as err:
        raise ConfigError(f"security: cannot set Zenoh config {key}: {err}") from None


@dataclass(frozen=True)
class SessionSecurity:
    """What every session of one secured graph shares: keys, mechanisms, rules."""

    keys: KeyFolder
    tls: bool = True
    usrpwd: bool = True
    access: AccessPolicy | None = None

    def endpoint(self, endpoint: str) -> str:
        return secure_endpoint(endpoint) if self.tls else endpoint

    def apply(self, conf: Any, subject: str, *, accepts: bool = True) -> Any:
        """Make ``conf`` (a ``zenoh.Config``) the session of ``subject``. ``accepts``:
        the session listens (a peer), so it needs the password dictionary to check
        whoever connects; a client only shows its own password."""
        if self.tls:
            mine = self.keys.subject(subject)
            _insert(conf, "transport/link/tls", {
                "root_ca_certificate": str(self.keys.ca_certificate.resolve()),
                "enable_mtls": True,
                "listen_private_key": str(mine.private_key.resolve()),
                "listen_certificate": str(mine.certificate.resolve()),
                "connect_private_key": str(mine.private_key.resolve()),
                "connect_certificate": str(mine.certificate.resolve()),
                "verify_name_on_connect": False,
            })
        if self.usrpwd:
            auth: dict[str, str] = {"user": subject, "password": self.keys.password(subject)}
            if accepts:
                auth["dictionary_file"] = str(self.keys.users_file.resolve())
            _insert(conf, "transport/auth/usrpwd", auth)
        if self.access is not None:
            _insert(conf, "access_control", self.access.to_zenoh())
        return conf


def tool_config(keys: KeyFolder, subject: str, hub: str, *, tls: bool = True,
                usrpwd: bool = True) -> Any:
    """A read-only tool's session: a Zenoh client of the hub (it accepts no links, so it
    holds only its own password), for ``--zenoh-config``. As a client, it fails to
    open when the hub is not up."""
    from stack.transport.config import TransportConfig

    conf = TransportConfig(mode="client", connect=(secure_endpoint(hub) if tls else hub,),
                           listen=()).to_zenoh()
    return SessionSecurity(keys, tls=tls, usrpwd=usrpwd).apply(conf, subject, accepts=False)


def write_tool_config(keys: KeyFolder, subject: str, hub: str, path: Path) -> Path:
    from stack.transport.config import write_config

    return write_config(tool_config(keys, subject, hub), path)
