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
# The image this tag names now: replaced by the build, it would linger as a dangling
# 1.5 GB image on every rebuild; removed below (that one only: the build cache stays).
previous="$(docker image inspect -f '{{.Id}}' "$SWARM_IMAGE" 2>/dev/null || true)"
"$here/build-base.sh"
"$here/fetch-wheels.sh"
log "building $SWARM_IMAGE from $SWARM_BASE_IMAGE"
# The legacy builder and BuildKit both work; --force-rm: a failed step leaves no
# container behind. Quiet unless it fails; the log, each line
# time-stamped (to see where the time goes), stays in the cache folder.
mkdir -p "$SWARM_DOCKER_CACHE"
build_log="$SWARM_DOCKER_CACHE/last-build.log"
if ! docker build --force-rm --build-arg BASE_IMAGE="$SWARM_BASE_IMAGE" -t "$SWARM_IMAGE" "$REPO_ROOT" 2>&1 \
        | while IFS= read -r line; do printf '%(%H:%M:%S)T %s\n' -1 "$line"; done >"$build_log"; then
    tail -n 40 "$build_log" >&2
    log "build failed; full log: $build_log"
    exit 1
fi
current="$(docker image inspect -f '{{.Id}}' "$SWARM_IMAGE")"
if [[ -n "$previous" && "$previous" != "$current" ]]; then
    docker image rm "$previous" >/dev/null 2>&1 || true  # still used by a container: keep
fi
# Each source change leaves the previous "source" stage (the context, wheels included)
# behind, untagged: keep the newest (the build cache of an unchanged tree), drop the rest.
docker images --filter dangling=true --filter label=org.swarm.stage=source \
        --format '{{.CreatedAt}}\t{{.ID}}' | sort -r | tail -n +2 | cut -f2 \
    | xargs -r docker image rm >/dev/null 2>&1 || true
log "image $SWARM_IMAGE ready in $((SECONDS - start)) s"
