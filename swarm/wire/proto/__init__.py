"""Protobuf schema of the swarm project (wire and file).

`swarm_pb2` is generated from `swarm.proto` by `tools/gen_proto.sh` and committed;
`tests/test_messages.py` checks that it is in sync with the .proto. Use the typed helpers in
`swarm.wire.messages` rather than parsing payloads directly.
"""

from swarm.wire.proto import swarm_pb2

__all__ = ["swarm_pb2"]
