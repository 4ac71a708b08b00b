# The paper's formation as six containers on one network; peers by service name.
# The image installs from a wheelhouse: `make wheelhouse` first (README, "docker
# compose"); TSITL_BASE names its base image (default python:3.11-slim).
# `docker compose up` runs the whole flight at --speedup 25 with a shared start:
# every service waits for the others through the `sync` volume (tsitl --sync-dir).
# `TSITL_PACE=--lockstep docker compose up` runs it in lockstep instead: the
# ground's clock (port 14901) grants sim time, nothing is lost (docs/LOCKSTEP.md).
# TSITL_FLAGS adds flags to every process (`TSITL_FLAGS="--duration 60"`).
# Every link is signed (MAVLink 2 signing and the lockstep's HMAC): the `keygen`
# service writes a new key for the run to the sync volume before the others start
# (a GCS gets it with `docker compose cp keygen:/sync/signing.key .`).
# The ground forwards MAVLink to a GCS on the host, at host.docker.internal:14550.
# `make test-compose` flies it on a real engine (tests/test_compose_engine.py).
x-build: &build
  build:
    context: .
    args:
      BASE: ${TSITL_BASE:-python:3.11-slim}
  image: telemetric-sitl

x-tsitl: &tsitl
  <<: *build
  networks: [formation]
  volumes:
    - sync:/sync
    - ./runs:/app/runs
  # every process sends to the GCS on the host (the UAVs their GCS streams too)
  extra_hosts: ["host.docker.internal:host-gateway"]
  depends_on:
    keygen:
      condition: service_completed_successfully

services:
  uav1:
    <<: *tsitl
    command: uav --sysid 1 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key ${TSITL_FLAGS:-}
    expose: ["14601/udp"]
  uav2:
    <<: *tsitl
    command: uav --sysid 2 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key ${TSITL_FLAGS:-}
    expose: ["14602/udp"]
  uav3:
    <<: *tsitl
    command: uav --sysid 3 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key ${TSITL_FLAGS:-}
    expose: ["14603/udp"]
  uav4:
    <<: *tsitl
    command: uav --sysid 4 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key ${TSITL_FLAGS:-}
    expose: ["14604/udp"]
  uav5:
    <<: *tsitl
    command: uav --sysid 5 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key ${TSITL_FLAGS:-}
    expose: ["14605/udp"]
  ground:
    <<: *tsitl
    command: ground --run-dir runs/compose --overwrite --no-progress ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key ${TSITL_FLAGS:-}
    expose: ["14900/udp", "14901/udp"]
  sync:
    <<: *tsitl
    # releases the start once all six are ready (what `tsitl up` does on one host)
    entrypoint: ["python", "-m", "emulator.runtime.shells.sync", "/sync", "6"]
  keygen:
    <<: *build
    volumes: [sync:/sync]
    # a new signing key for this run (tsitl up makes one the same way)
    command: keygen --replace /sync/signing.key

networks:
  formation: {}

volumes:
  sync: {}
