"""What crosses the bus: key expressions, protobuf messages and their checks, Zenoh sessions.

- :mod:`~swarm.wire.keys`: the key expressions of a run (``swarm/<run>/...``).
- :mod:`~swarm.wire.proto`: the protobuf schema (``swarm.proto``) and its generated code.
- :mod:`~swarm.wire.messages`: encode and decode with a CRC, field by field checks.
- :mod:`~swarm.wire.checks`: the range checks every decoded message passes.
- :mod:`~swarm.wire.examples`: one valid example of every message (tests, fuzzing).
- :mod:`~swarm.wire.transport`: :class:`~swarm.wire.transport.Bus`, a Zenoh session.
"""
