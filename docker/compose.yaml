# The whole ARTgrid stack: a Zenoh router, the service, the robot bridge and the simulated arm.
#   docker compose -f docker/compose.yaml up --build
# REST is published on 127.0.0.1:8000 only. Set ARTGRID_API_TOKEN before exposing it anywhere else.

x-artgrid-image: &artgrid-image
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: artgrid:latest
  restart: unless-stopped

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    ports:
      - "127.0.0.1:7447:7447"
    environment:
      RUST_LOG: info

  artgrid:
    <<: *artgrid-image
    command:
      - serve
      - --host
      - 0.0.0.0
      - --port
      - "8000"
      - --data-dir
      - /data
      - --zenoh-mode
      - client
      - --zenoh-connect
      - tcp/zenoh:7447
    environment:
      ARTGRID_API_TOKEN: ${ARTGRID_API_TOKEN:-change-me-artgrid-token}
      ARTGRID_INSTANCE_NAME: artgrid-1
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - artgrid-data:/data
    depends_on:
      - zenoh
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s

  sim-arm:
    <<: *artgrid-image
    command: [sim-arm, --host, 0.0.0.0, --port, "7460", --time-scale, "1", --world, /data/world.json]
    expose:
      - "7460"
    volumes:
      - arm-data:/data

  bridge:
    <<: *artgrid-image
    command: [bridge, --connect, tcp/zenoh:7447, --arm-host, sim-arm, --arm-port, "7460", --cell, "*",
              --log, /data/bridge.jsonl]
    volumes:
      - bridge-data:/data
    depends_on:
      artgrid:
        condition: service_healthy
      sim-arm:
        condition: service_started

  # Sharded: two instances own different cells behind the one router. Start them by name, without the default
  # "artgrid" service (it owns every cell, so the shards would refuse to start beside it):
  #   docker compose -f docker/compose.yaml --profile sharded up --build zenoh artgrid-line1 artgrid-line2
  # Each REST API serves every cell; requests for the other instance's cells are forwarded to it over Zenoh.
  # One volume for both: a replacement started with the same --cells takes over the same memory.
  artgrid-line1:
    <<: *artgrid-image
    profiles: [sharded]
    command: [serve, --host, 0.0.0.0, --port, "8000", --data-dir, /data, --zenoh-mode, client,
              --zenoh-connect, tcp/zenoh:7447, --cells, "line1-*", --instance-name, artgrid-line1]
    environment:
      ARTGRID_API_TOKEN: ${ARTGRID_API_TOKEN:-change-me-artgrid-token}
    ports:
      - "127.0.0.1:8001:8000"
    volumes:
      - artgrid-shards:/data
    depends_on:
      - zenoh

  artgrid-line2:
    <<: *artgrid-image
    profiles: [sharded]
    command: [serve, --host, 0.0.0.0, --port, "8000", --data-dir, /data, --zenoh-mode, client,
              --zenoh-connect, tcp/zenoh:7447, --cells, "line2-*", --instance-name, artgrid-line2]
    environment:
      ARTGRID_API_TOKEN: ${ARTGRID_API_TOKEN:-change-me-artgrid-token}
    ports:
      - "127.0.0.1:8002:8000"
    volumes:
      - artgrid-shards:/data
    depends_on:
      - zenoh

volumes:
  artgrid-data:
  arm-data:
  bridge-data:
  artgrid-shards:
