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
# The legacy builder and BuildKit both work. Quiet unless it fails; the log, each line
# time-stamped (to see where the time goes), stays in the cache folder.
mkdir -p "$SWARM_DOCKER_CACHE"
build_log="$SWARM_DOCKER_CACHE/last-build.log"
if ! docker build --build-arg BASE_IMAGE="$SWARM_BASE_IMAGE" -t "$SWARM_IMAGE" "$REPO_ROOT" 2>&1 \
        | while IFS= read -r line; do printf '%(%H:%M:%S)T %s\n' -1 "$line"; done >"$build_log"; then
    tail -n 40 "$build_log" >&2
    log "build failed; full log: $build_log"
    exit 1
fi
log "image $SWARM_IMAGE ready in $((SECONDS - start)) s"
