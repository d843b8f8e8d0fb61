# One zenoh router, one coordinator solving a problem, N workers:
#   docker compose -f docker/compose.yaml up --build --scale worker=4
# The policy file lands in docker/out/policy.json. Workers on other machines join with
#   docker run stamp-worker --connect tcp/ROUTER_HOST:7447
name: stamp
services:
  router:
    build: {context: .., dockerfile: docker/Dockerfile.coordinator}
    image: stamp-coordinator
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]
  coordinator:
    image: stamp-coordinator
    depends_on: [router]
    command: ["solve", "cluttered_table", "--problem", "cluttered-15", "--seed", "1",
              "--workers", "0", "--connect", "tcp/router:7447", "--time-limit", "300",
              "--json", "--out", "/out/policy.json"]
    volumes: ["./out:/out"]
  worker:
    build: {context: .., dockerfile: docker/Dockerfile.worker}
    image: stamp-worker
    depends_on: [router]
    command: ["--connect", "tcp/router:7447"]
    deploy: {replicas: 2}
