# One image for every swarm process: router, plant, agents, recorder (and the Rerun viewer).
#
#   docker build -t swarm:latest .
#   docker build --build-arg BASE_IMAGE=swarm-base:test -t swarm:latest .   # no registry
#
# Python packages come from PyPI, or, when docker/wheels/ holds wheels (see
# docker/fetch-wheels.sh), from those wheels only, with no network access at all.
# Works with the legacy builder and BuildKit alike (no BuildKit-only syntax).

ARG BASE_IMAGE=python:3.11-slim

# ---- deps: the virtualenv with the project's dependencies -------------------------
# A separate stage so that the wheels (~370 MB) never end up in a layer of the final
# image, and so that the dependency layer is rebuilt only when pyproject.toml changes.
FROM ${BASE_IMAGE} AS deps
SHELL ["/bin/sh", "-eu", "-c"]
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PIP_ROOT_USER_ACTION=ignore
# A venv in both cases: python:3.11-slim's own site-packages would do, but Debian's
# python3 (the locally made base) refuses system-wide pip installs (PEP 668).
RUN python3 -m venv /opt/venv
COPY docker/wheels/ /wheels/
COPY pyproject.toml /tmp/pyproject.toml
# The dependency list is read from pyproject.toml, the single source of truth.
# --no-index whenever wheels were staged: a partial set must fail, not half-download.
# The build requirements are kept as wheels in /opt/buildreqs so that the final stage can
# `pip install .` without any network either.
RUN if ls /wheels/*.whl >/dev/null 2>&1; then \
        export PIP_NO_INDEX=1 PIP_FIND_LINKS=/wheels; \
    fi; \
    /opt/venv/bin/python -c 'import tomllib, sys; m = tomllib.load(open(sys.argv[1], "rb")); \
print("\n".join(m["project"]["dependencies"])); \
print("\n".join(m["build-system"]["requires"]), file=open("/tmp/buildreqs.txt", "w"))' \
        /tmp/pyproject.toml >/tmp/requirements.txt; \
    /opt/venv/bin/pip install -r /tmp/requirements.txt; \
    /opt/venv/bin/pip wheel --wheel-dir /opt/buildreqs -r /tmp/buildreqs.txt

# ---- source: the build context minus the staged wheels ------------------------------
# .dockerignore cannot drop docker/wheels/ (the deps stage needs it), so the source tree
# is trimmed here and only the trimmed copy reaches the final image.
FROM ${BASE_IMAGE} AS source
# Labelled so that docker/build-image.sh can prune the stale copies (~400 MB each).
LABEL org.swarm.stage=source
COPY . /src
RUN rm -rf /src/docker

# ---- runtime ----------------------------------------------------------------------
# Every step that does not depend on the dependencies or the source comes first: on a
# slow storage driver (fuse-overlayfs here) each step on top of the 1.3 GB venv layer
# costs seconds, even a metadata one, so only five steps follow it.
FROM ${BASE_IMAGE}
SHELL ["/bin/sh", "-eu", "-c"]

# uid 1000: the usual first user on a Linux host, so bind-mounted output is theirs by
# default; compose may still run any service as another uid (the recorder does).
# numba caches compiled code (cache=True) next to the module by default, in the
# root-owned site-packages, and fails there; NUMBA_CACHE_DIR points it elsewhere. The
# kernels compiled ahead of time live in SWARM_KERNELS_DIR.
RUN useradd --uid 1000 --user-group --create-home --shell /usr/sbin/nologin swarm \
    && mkdir -p /recordings /var/cache/numba /var/cache/swarm \
    && chown swarm:swarm /recordings \
    && chmod 1777 /var/cache/numba /var/cache/swarm

# HOME is fixed (not taken from /etc/passwd) so that a service run as another uid (the
# recorder runs as the invoking user) still finds the Rerun settings written below.
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_ROOT_USER_ACTION=ignore \
    NUMBA_CACHE_DIR=/var/cache/numba \
    SWARM_KERNELS_DIR=/var/cache/swarm \
    MPLCONFIGDIR=/tmp/matplotlib \
    HOME=/home/swarm
WORKDIR /home/swarm
EXPOSE 7447
ENTRYPOINT ["swarm"]
CMD ["--help"]

COPY --from=deps /opt /opt
# Rerun's usage analytics: off, containers must not phone home (a config file, read by
# the viewer and the SDK alike; world-readable, so any uid gets it).
RUN rerun analytics disable >/dev/null 2>&1 \
    && test -f /home/swarm/.config/rerun/analytics.json \
    && chown -R 1000:1000 /home/swarm
COPY --from=source /src /src
# Installed the way the README installs it (`pip install .` in the checkout); the
# dependencies are already there, so pip needs nothing but the build backend, from the
# wheels kept by the deps stage: no network.
RUN PIP_NO_INDEX=1 PIP_FIND_LINKS=/opt/buildreqs pip install /src \
    && rm -rf /opt/buildreqs /src/build \
    && swarm --help >/dev/null
# Numeric, so that runtimes can tell it is not root without reading /etc/passwd.
USER 1000:1000
# The kernels compiled ahead of time, here (generic CPU target: the image runs on any host
# of its architecture): agents then never load numba (70 MB per process instead of 180)
# and start at once. A base without a C compiler (python:3.11-slim) gets numba's JIT
# instead, its cache filled here, as the runtime user who owns it: a cold agent would
# spend ~20 s in the JIT on its first ticks. The short runs of the paper scenario reach
# every function of the dnn and pdnn solvers.
RUN if command -v cc >/dev/null; then swarm kernels build; fi \
    && swarm sim paper --set scenario.duration_s=2 --no-record --quiet >/dev/null \
    && swarm sim paper --solver pdnn --set scenario.duration_s=2 --no-record --quiet >/dev/null
