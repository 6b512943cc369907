# Plant, controller and zenoh router in separate containers (SPEC §4, §5, §7), secured.
#
# First, on the host, once (the arguments are `x-secure-init` below):
#   quadctl secure init secrets --host zenoh-router --listen tls/0.0.0.0:7447 \
#       --connect tls/zenoh-router:7447 --connect tls/localhost:7447
# then:
#   docker compose -f docker/compose.yaml up --build
#
# The controller flies the paper's helix against the plant over MAVLink/UDP in real time,
# both links signed with secrets/mavlink.key (the plant listens on 0.0.0.0: nothing it
# receives counts unless signed); it sends signed GCS telemetry to the host's 14550
# (MAVProxy: set allow_unsigned 0; module load signing; signing key PASSPHRASE), joins
# the router over TLS with its certificate and password, and writes its tlog and record to
# ./runs when stopped (docker compose down: SIGTERM). From the host:
#   quadctl send setpoint 0 0 2 --zenoh-config secrets/sender.json5
#   quadctl watch --zenoh-config secrets/watcher.json5
# The secrets directory is mounted read-only; each file is 0600 (root reads it here).
name: quadctl

x-secure-init: [--host, zenoh-router, --listen, "tls/0.0.0.0:7447", --connect, "tls/zenoh-router:7447", --connect, "tls/localhost:7447"]

x-quadctl: &quadctl
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: quadctl:latest
  init: true
  volumes:
    - ../secrets:/run/secrets/quadctl:ro

services:
  zenoh-router:
    <<: *quadctl
    command: ["router", "--zenoh-config", "/run/secrets/quadctl/router.json5"]
    ports:
      - "7447:7447/tcp"

  plant:
    <<: *quadctl
    command:
      - plant
      - --listen
      - udpin:0.0.0.0:4560
      - --signing-key
      - /run/secrets/quadctl/mavlink.key
      - --realtime
      - --scenario
      - "1"

  controller:
    <<: *quadctl
    depends_on: [plant, zenoh-router]
    command:
      - controller
      - --plant
      - udpout:plant:4560
      - --signing-key
      - /run/secrets/quadctl/mavlink.key
      - --realtime
      - --trajectory
      - helix
      - --gcs
      - udpout:host.docker.internal:14550
      - --tlog
      - /runs/flight.tlog
      - --out
      - /runs
      - --zenoh-config
      - /run/secrets/quadctl/controller.json5
    extra_hosts:
      - "host.docker.internal:host-gateway"
    volumes:
      - ../secrets:/run/secrets/quadctl:ro
      - ../runs:/runs
    stop_grace_period: 10s
