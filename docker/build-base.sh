#!/usr/bin/env bash
# shellcheck source-path=SCRIPTDIR
# Build the local base image (default swarm-base:test) from Debian packages.
#
# The engine here has no registry, so python:3.11-slim cannot be pulled; this makes
# an equivalent from Debian bookworm (whose python3 is 3.11) with debootstrap and
# imports it. The result is cached twice, keyed by everything that goes into it:
#   1. in the engine: the image carries a label with the key; a match means done;
#   2. on disk: the root filesystem tarball, so a pruned engine re-imports in seconds.
set -euo pipefail
# shellcheck source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"

SUITE="${SWARM_BASE_SUITE:-bookworm}"
MIRROR="${SWARM_BASE_MIRROR:-http://deb.debian.org/debian}"
# ca-certificates: pip inside the image build talks HTTPS to PyPI. gcc, libc6-dev and
# python3-dev: the image compiles the numeric kernels ahead of time (`swarm kernels build`),
# so that its agents run without numba's JIT (70 MB per process instead of 180); g++
# because numba's pycc insists on finding a C++ compiler too.
PACKAGES="python3,python3-venv,python3-pip,ca-certificates,gcc,g++,libc6-dev,python3-dev"

key="$( { echo "$SUITE $MIRROR $PACKAGES"; cat "${BASH_SOURCE[0]}"; } | content_key)"

if [[ "$(docker image inspect -f '{{ index .Config.Labels "org.swarm.base-key" }}' \
        "$SWARM_BASE_IMAGE" 2>/dev/null || true)" == "$key" ]]; then
    log "base image $SWARM_BASE_IMAGE is up to date (key $key)"
    exit 0
fi

mkdir -p "$SWARM_DOCKER_CACHE/debs"
tarball="$SWARM_DOCKER_CACHE/base-$key.tar"

if [[ ! -s "$tarball" ]]; then
    [[ $EUID -eq 0 ]] || { log "debootstrap needs root"; exit 1; }
    command -v debootstrap >/dev/null || { log "install debootstrap (apt-get install debootstrap)"; exit 1; }
    rootfs="$(mktemp -d "$SWARM_DOCKER_CACHE/rootfs.XXXXXX")"
    trap 'rm -rf "$rootfs"' EXIT
    log "debootstrap $SUITE into $rootfs"
    # --cache-dir keeps the .debs, so a rebuild after a script change downloads nothing.
    debootstrap --variant=minbase --include="$PACKAGES" \
        --cache-dir="$SWARM_DOCKER_CACHE/debs" "$SUITE" "$rootfs" "$MIRROR" \
        >"$SWARM_DOCKER_CACHE/debootstrap.log" 2>&1 \
        || { tail -n 30 "$SWARM_DOCKER_CACHE/debootstrap.log" >&2; exit 1; }
    # Trim what an image does not need (apt lists, docs, man pages, the .deb cache).
    rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/archives/*.deb \
        "$rootfs"/usr/share/doc/* "$rootfs"/usr/share/man/* "$rootfs"/usr/share/locale/*
    # Write to a temporary name first: an interrupted run must not leave a truncated cache.
    tar --numeric-owner -C "$rootfs" -cf "$tarball.part" .
    mv "$tarball.part" "$tarball"
fi

log "importing $tarball as $SWARM_BASE_IMAGE"
docker import \
    --change "LABEL org.swarm.base-key=$key" \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin LANG=C.UTF-8' \
    --change 'CMD ["python3"]' \
    - "$SWARM_BASE_IMAGE" <"$tarball" >/dev/null
log "base image $SWARM_BASE_IMAGE ready (key $key)"
