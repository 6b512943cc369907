# Plant, controller and zenoh router in separate containers (SPEC §4, §5).
#   docker compose -f docker/compose.yaml up --build
# The controller flies the paper's helix against the plant over MAVLink/UDP in real time,
# sends GCS telemetry to QGroundControl / MAVProxy on the host (udp 14550), takes commands
# through the router (host: quadctl send ... --zenoh-endpoint tcp/127.0.0.1:7447), and
# writes its tlog and record to ./runs when stopped (docker compose down: SIGTERM).
# To run a daemon on another host, point --plant (or --listen) at that host instead.
name: quadctl

x-quadctl: &quadctl
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: quadctl:latest
  init: true

services:
  zenoh-router:
    <<: *quadctl
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "7447:7447/tcp"

  plant:
    <<: *quadctl
    command:
      - plant
      - --listen
      - udpin:0.0.0.0:4560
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
      - /etc/quadctl/zenoh.json5
    extra_hosts:
      - "host.docker.internal:host-gateway"
    volumes:
      - ../runs:/runs
      - ./zenoh-controller.json5:/etc/quadctl/zenoh.json5:ro
    stop_grace_period: 10s
