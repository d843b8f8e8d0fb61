# The stamp service: one zenoh router, the coordinator (stamp serve: HTTP API, dashboard,
# problems kept in SQLite on a volume) and N workers:
#   STAMP_TOKEN=change-me docker compose -p stamp -f docker/compose.yaml up --build --scale worker=4
# The API and dashboard: http://HOST:8000 (every route but /healthz needs
# "Authorization: Bearer $STAMP_TOKEN"). Workers on other machines join with
#   docker run stamp-worker --connect tcp/ROUTER_HOST:7447
services:
  router:
    build: {context: .., dockerfile: docker/Dockerfile.coordinator}
    image: stamp-coordinator
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]
  coordinator:
    image: stamp-coordinator
    depends_on: [router]
    command: ["serve", "--http", "0.0.0.0:8000", "--workers", "0",
              "--connect", "tcp/router:7447", "--db", "/data/stamp.db"]
    environment:
      STAMP_TOKEN: ${STAMP_TOKEN:?set STAMP_TOKEN to the token clients must send}
    ports: ["8000:8000"]
    volumes: ["stamp-data:/data"]
    healthcheck:
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 3s
      retries: 3
    restart: unless-stopped
  worker:
    build: {context: .., dockerfile: docker/Dockerfile.worker}
    image: stamp-worker
    depends_on: [router]
    command: ["--connect", "tcp/router:7447"]
    deploy: {replicas: 2}
    restart: unless-stopped
volumes:
  stamp-data:
