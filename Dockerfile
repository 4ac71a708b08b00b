# One image for every role: `tsitl uav --sysid N` or `tsitl ground`.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY emulator ./emulator
COPY ground ./ground
COPY protocol ./protocol
RUN pip install --no-cache-dir . \
    && python -c "from protocol.dialect import load_dialect; load_dialect()"
ENV TSITL_CACHE_DIR=/root/.cache/telemetric-sitl
ENTRYPOINT ["tsitl"]
