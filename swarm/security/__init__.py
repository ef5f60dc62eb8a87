"""Credentials of a secured bus: a CA, per-role certificates, Zenoh TLS configs and the ACL.

- :mod:`~swarm.security.credentials`: ``swarm credentials init``, the files, their checks.
- :mod:`~swarm.security.policy`: which role may publish and read which keys (Zenoh ACL).

Imports only ``swarm.wire.keys`` of the swarm, and ``cryptography``; never zenoh.
"""
