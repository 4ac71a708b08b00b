# The paper's formation as six containers on one network; peers by service name.
# `docker compose up` runs the whole flight at --speedup 25 with a shared start:
# every service waits for the others through the `sync` volume (tsitl --sync-dir).
# `TSITL_PACE=--lockstep docker compose up` runs it in lockstep instead: the
# ground's clock (port 14901) grants sim time, nothing is lost (docs/LOCKSTEP.md).
# Every link is signed (MAVLink 2 signing and the lockstep's HMAC): the `keygen`
# service writes a new key for the run to the sync volume before the others start
# (a GCS gets it with `docker compose cp keygen:/sync/signing.key .`).
# Validated here with `docker-compose config` (tests/test_compose.py).
x-tsitl: &tsitl
  build: .
  image: telemetric-sitl
  networks: [formation]
  volumes:
    - sync:/sync
    - ./runs:/app/runs
  depends_on:
    keygen:
      condition: service_completed_successfully

services:
  uav1:
    <<: *tsitl
    command: uav --sysid 1 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key
    expose: ["14601/udp"]
  uav2:
    <<: *tsitl
    command: uav --sysid 2 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key
    expose: ["14602/udp"]
  uav3:
    <<: *tsitl
    command: uav --sysid 3 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key
    expose: ["14603/udp"]
  uav4:
    <<: *tsitl
    command: uav --sysid 4 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key
    expose: ["14604/udp"]
  uav5:
    <<: *tsitl
    command: uav --sysid 5 ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key
    expose: ["14605/udp"]
  ground:
    <<: *tsitl
    command: ground --run-dir runs/compose --no-progress ${TSITL_PACE:---speedup 25} --bind 0.0.0.0 --uav-host "uav{sysid}" --ground-host ground --out host.docker.internal:14550 --sync-dir /sync --signing-key /sync/signing.key
    expose: ["14900/udp", "14901/udp"]
    extra_hosts: ["host.docker.internal:host-gateway"]
  sync:
    <<: *tsitl
    # releases the start once all six are ready (what `tsitl up` does on one host)
    entrypoint: ["python", "-m", "emulator.runtime.sync", "/sync", "6"]
  keygen:
    image: telemetric-sitl
    build: .
    volumes: [sync:/sync]
    # a new signing key for this run (tsitl up makes one the same way)
    command: keygen --replace /sync/signing.key

networks:
  formation: {}

volumes:
  sync: {}
