#!/usr/bin/env bash
# shellcheck source-path=SCRIPTDIR
# Download the image's Python dependencies as wheels on the host and stage them in
# docker/wheels/ (inside the build context), for builds that cannot reach PyPI.
#
# Why on the host: on machines behind a TLS-intercepting proxy (like the CI here) the
# build containers do not trust the proxy's certificate, while the host's pip does.
# The Dockerfile installs from docker/wheels/ with --no-index whenever it holds wheels.
#
# The wheels are for the image, not the host: CPython 3.11, x86_64, glibc <= 2.36
# (Debian bookworm, which is also what python:3.11-slim is built on).
# Cached in $SWARM_DOCKER_CACHE/wheels-<key>, keyed by the requirements and this script.
set -euo pipefail
# shellcheck source=common.sh
source "$(dirname "${BASH_SOURCE[0]}")/common.sh"

PY="${SWARM_HOST_PYTHON:-python3}"
stage="$REPO_ROOT/docker/wheels"

# The runtime dependencies and the build backend (pip install . builds the project in
# an isolated environment, which with --no-index needs setuptools and wheel as wheels).
reqs="$("$PY" - "$REPO_ROOT/pyproject.toml" <<'PYEOF'
import sys, tomllib
with open(sys.argv[1], "rb") as f:
    meta = tomllib.load(f)
print("\n".join(meta["build-system"]["requires"] + meta["project"]["dependencies"]))
PYEOF
)"

key="$( { echo "$reqs"; cat "${BASH_SOURCE[0]}"; } | content_key)"
cache="$SWARM_DOCKER_CACHE/wheels-$key"

if [[ ! -f "$cache/.complete" ]]; then
    log "downloading wheels into $cache"
    rm -rf "$cache" && mkdir -p "$cache"
    # pip does not expand manylinux_2_X tags to older ones: list every glibc up to 2.36.
    platforms=(--platform manylinux2014_x86_64 --platform linux_x86_64)
    for minor in $(seq 17 36); do platforms+=(--platform "manylinux_2_${minor}_x86_64"); done
    # --only-binary: the image has no compiler; an sdist-only dependency must fail here,
    # loudly, not half-way through the image build.
    printf '%s\n' "$reqs" >"$cache/requirements.txt"
    "$PY" -m pip download --quiet --dest "$cache" --only-binary=:all: \
        --implementation cp --python-version 3.11 --abi cp311 --abi abi3 --abi none \
        "${platforms[@]}" -r "$cache/requirements.txt"
    touch "$cache/.complete"
else
    log "wheels cached in $cache"
fi

# Stage: replace whatever an older run left, hard links when the filesystems allow.
find "$stage" -maxdepth 1 -name '*.whl' -delete
cp -l "$cache"/*.whl "$stage"/ 2>/dev/null || cp "$cache"/*.whl "$stage"/
log "staged $(find "$stage" -maxdepth 1 -name '*.whl' | wc -l) wheels in $stage"
