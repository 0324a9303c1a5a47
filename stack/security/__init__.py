"""Zenoh's own security for a process graph (docs/security.md): the key folder
(``keys``), the access-control rules generated from the graph (``acl``) and a session's
TLS, user-password and access-control settings (``session``). Import each name from the
module that defines it; this package re-exports nothing."""
