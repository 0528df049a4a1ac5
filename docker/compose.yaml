# The whole ARTgrid stack: a Zenoh router, the service, the robot bridge and the simulated arm.
#   openssl rand -hex 16 > docker/artgrid-token       # the API token, a file the host keeps (mode 0644)
#   docker compose -f docker/compose.yaml up --build
#   artgrid cells --token-file docker/artgrid-token  # the host's CLI reads the same file back
# REST is published on 127.0.0.1:8000 only. The service refuses to start without the token file (or with an
# empty one); there is no built-in default token.
# The router image is pinned to the minor version of the eclipse-zenoh Python package in pyproject.toml
# (tests/docker/test_compose.py checks that they agree): Zenoh speaks one protocol within a minor version.

x-artgrid-image: &artgrid-image
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: artgrid:latest
  restart: unless-stopped

# Every instance of the service: the token from the secret file, health on /readyz, and it starts only once the
# router answers (a client-mode instance that still finds no router retries with backoff, one log line a try).
x-artgrid-service: &artgrid-service
  <<: *artgrid-image
  secrets:
    - artgrid_token
  depends_on:
    zenoh:
      condition: service_healthy
  healthcheck:
    test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=3)"]
    interval: 10s
    timeout: 5s
    retries: 5
    start_period: 20s

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    # The REST plugin answers the health check inside the container only (it is not published).
    command: ["--rest-http-port", "127.0.0.1:8000"]
    ports:
      - "127.0.0.1:7447:7447"
    environment:
      RUST_LOG: info
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/local/router"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s

  artgrid:
    <<: *artgrid-service
    command: [serve, --host, 0.0.0.0, --port, "8000", --data-dir, /data, --token-file, /run/secrets/artgrid_token,
              --zenoh-mode, client, --zenoh-connect, tcp/zenoh:7447, --instance-name, artgrid-1]
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - artgrid-data:/data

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
      zenoh:
        condition: service_healthy
      artgrid:
        condition: service_healthy
      sim-arm:
        condition: service_started

  # Sharded: two instances own different cells behind the one router, their memories in one PostgreSQL
  # database (no shared folder). Start them by name, without the default "artgrid" service (it owns every cell,
  # so the shards would refuse to start beside it):
  #   openssl rand -hex 16 > docker/artgrid-db-password   # the database password, a file the host keeps
  #   docker compose -f docker/compose.yaml --profile sharded up --build zenoh postgres artgrid-line1 artgrid-line2
  # Each REST API serves every cell; requests for the other instance's cells are forwarded to it over Zenoh.
  # Each instance holds a lease on its cells in the database: a replacement started with the same --cells, on
  # any host that reaches the database, takes them over once a dead owner's lease expires (at once after a clean
  # stop); with --standby it waits for that instead of refusing to start.
  postgres:
    image: postgres:16
    profiles: [sharded]
    restart: unless-stopped
    secrets:
      - artgrid_db_password
    environment:
      POSTGRES_USER: artgrid
      POSTGRES_DB: artgrid
      POSTGRES_PASSWORD_FILE: /run/secrets/artgrid_db_password
    expose:
      - "5432"
    volumes:
      - artgrid-db:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U artgrid -d artgrid"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 10s

  artgrid-line1:
    <<: *artgrid-service
    profiles: [sharded]
    command: [serve, --host, 0.0.0.0, --port, "8000", --store, "postgresql://artgrid@postgres:5432/artgrid",
              --store-password-file, /run/secrets/artgrid_db_password, --token-file, /run/secrets/artgrid_token,
              --zenoh-mode, client, --zenoh-connect, tcp/zenoh:7447, --cells, "line1-*", --instance-name,
              artgrid-line1]
    secrets:
      - artgrid_token
      - artgrid_db_password
    depends_on:
      zenoh:
        condition: service_healthy
      postgres:
        condition: service_healthy
    ports:
      - "127.0.0.1:8001:8000"

  artgrid-line2:
    <<: *artgrid-service
    profiles: [sharded]
    command: [serve, --host, 0.0.0.0, --port, "8000", --store, "postgresql://artgrid@postgres:5432/artgrid",
              --store-password-file, /run/secrets/artgrid_db_password, --token-file, /run/secrets/artgrid_token,
              --zenoh-mode, client, --zenoh-connect, tcp/zenoh:7447, --cells, "line2-*", --instance-name,
              artgrid-line2]
    secrets:
      - artgrid_token
      - artgrid_db_password
    depends_on:
      zenoh:
        condition: service_healthy
      postgres:
        condition: service_healthy
    ports:
      - "127.0.0.1:8002:8000"

secrets:
  artgrid_token:
    file: ./artgrid-token
  artgrid_db_password:
    file: ./artgrid-db-password

volumes:
  artgrid-data:
  arm-data:
  bridge-data:
  artgrid-db:
