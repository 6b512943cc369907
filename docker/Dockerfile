# quadctl: the MAVLink SITL plant, the flight controller and a zenoh router, one image.
# Build from the repository root:  docker build -f docker/Dockerfile -t quadctl .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
WORKDIR /opt/quadctl
COPY pyproject.toml README.md ./
COPY quadctl ./quadctl
COPY plant ./plant
COPY bridge ./bridge
RUN pip install --no-cache-dir . && rm -rf /opt/quadctl/build

# MAVLink: the plant listens on 4560/udp (+ instance); GCS telemetry goes out to 14550/udp.
# zenoh: the router listens on 7447/tcp.
EXPOSE 4560/udp 7447/tcp
WORKDIR /runs
ENTRYPOINT ["quadctl"]
CMD ["--help"]
