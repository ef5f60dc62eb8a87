#!/usr/bin/env bash
# shellcheck source-path=SCRIPTDIR
# Build the project image ($SWARM_IMAGE, default swarm:latest) on a machine without a
# container registry: the base from Debian packages, the Python packages as wheels
# downloaded on the host. Each step is cached; a rerun with nothing changed takes seconds.
#
#   docker/build-image.sh                  # then: docker compose up --no-build ...
#   SWARM_IMAGE=swarm:test docker/build-image.sh
set -euo pipefail
here="$(dirname "${BASH_SOURCE[0]}")"
# shellcheck source=common.sh
source "$here/common.sh"

start=$SECONDS
"$here/build-base.sh"
"$here/fetch-wheels.sh"
log "building $SWARM_IMAGE from $SWARM_BASE_IMAGE"
# The legacy builder and BuildKit both work; quiet unless it fails (the log says why).
build_log="$(mktemp)"
trap 'rm -f "$build_log"' EXIT
if ! docker build --build-arg BASE_IMAGE="$SWARM_BASE_IMAGE" -t "$SWARM_IMAGE" \
        "$REPO_ROOT" >"$build_log" 2>&1; then
    tail -n 40 "$build_log" >&2
    exit 1
fi
log "image $SWARM_IMAGE ready in $((SECONDS - start)) s"
