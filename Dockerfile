# One image for every role: `tsitl uav --sysid N` or `tsitl ground`.
#
# It installs from a wheelhouse made on the host (`make wheelhouse`: the wheels of
# requirements.lock and the project's own), with no index: the image holds exactly
# the versions the lock names, and building it reaches no package registry.
# BASE: any Debian-like image with python3 and its venv module; python:3.11-slim by
# default, or one made without a registry (`make base-image`: debootstrap, then
# `docker import`; README, "docker compose").
ARG BASE=python:3.11-slim

# the virtual environment, made beside the wheelhouse ...
FROM ${BASE} AS venv
COPY build/wheelhouse /wheelhouse
RUN python3 -m venv /opt/tsitl \
    && /opt/tsitl/bin/pip install --no-cache-dir --no-index --find-links /wheelhouse \
       -r /wheelhouse/requirements.lock /wheelhouse/telemetric_sitl-*.whl \
    && /opt/tsitl/bin/tsitl dialect --install >/dev/null

# ... and taken alone into the image (the wheelhouse stays in the first stage)
FROM ${BASE}
COPY --from=venv /opt/tsitl /opt/tsitl
ENV PATH=/opt/tsitl/bin:$PATH \
    TSITL_CACHE_DIR=/root/.cache/telemetric-sitl
WORKDIR /app
RUN tsitl --version
ENTRYPOINT ["tsitl"]
