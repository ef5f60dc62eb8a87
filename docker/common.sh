# Shared settings for the docker/ scripts (sourced, not executed).
# shellcheck shell=bash

# The repository root, whatever the caller's working directory.
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export REPO_ROOT

# Expensive artefacts (the debootstrapped root filesystem, the downloaded wheels)
# live outside the work tree, keyed by content, so that a fresh clone (CI) on the
# same machine reuses them. Override with SWARM_DOCKER_CACHE.
SWARM_DOCKER_CACHE="${SWARM_DOCKER_CACHE:-/var/tmp/swarm-docker-cache}"
export SWARM_DOCKER_CACHE

# The local stand-in for python:3.11-slim (no registry here to pull it from).
SWARM_BASE_IMAGE="${SWARM_BASE_IMAGE:-swarm-base:test}"
export SWARM_BASE_IMAGE

# The project's image, as docker-compose.yml names it.
SWARM_IMAGE="${SWARM_IMAGE:-swarm:latest}"
export SWARM_IMAGE

log() { printf '[%s] %s\n' "$(date +%H:%M:%S)" "$*" >&2; }

# sha256 of stdin, first 16 hex digits: short but collision-safe enough for a cache key.
content_key() { sha256sum | cut -c1-16; }
