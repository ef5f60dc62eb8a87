#!/usr/bin/env bash
# Regenerate swarm/wire/proto/swarm_pb2.py (+ .pyi) from swarm/wire/proto/swarm.proto with the protoc
# bundled in grpcio-tools (a dev dependency), so no system protoc is needed.
#
# The proto is compiled from the repository root so that its descriptor is registered as
# "swarm/wire/proto/swarm.proto" (a unique name in protobuf's global pool and in MCAP schemas).
# tests/test_messages.py regenerates into a temporary folder and compares with the committed files.
#
# Usage: tools/gen_proto.sh [OUT_ROOT]   (default: the repository root)
#        PYTHON=/path/to/python tools/gen_proto.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
OUT="${1:-.}"
"$PYTHON" -m grpc_tools.protoc -I. --python_out="$OUT" --pyi_out="$OUT" swarm/wire/proto/swarm.proto
