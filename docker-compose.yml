# The full simulation: a Zenoh router, Redis, the five services and an evaluation.
#
#   docker compose up --build                          # runs the evaluation into ./results
#   docker compose up --scale ranker-worker=4          # more ranking throughput
#   docker compose -f docker-compose.yml -f compose.gpu.yaml up   # rank with a served LLM
#
# Every service runs in Zenoh client mode against the router; configuration is environment
# only (.env lists every port and address). The services' healthchecks read their own
# heartbeat (`lgr status --here`) or HTTP /readyz.
#
# Secure by default: both host ports need credentials. Before the first `up`, make the
# deployment's CA, certificates, passwords and ranker token into ./secrets (ignored by git and
# by image builds; the containers run as uid 10001 and must read it):
#
#   lgr certs --out secrets [--host NAME-OF-THIS-HOST] && sudo chown -R 10001 secrets
#
# The router (`lgr router`) serves TLS and requires a client certificate signed by that CA,
# admits only the users of secrets/users.txt, and allows each user only the keys its principal
# is granted in lgr_common.keys.GRANTS. Each service joins with its own certificate and its own
# secrets/<principal>.env (user, password); the ranker API requires the bearer token of
# secrets/ranker.env. A robot or remote service joins at tls/HOST:${ZENOH_PORT} with the files
# of its principal (a real robot: simulator's). `lgr up` on one machine stays the insecure
# loopback mode.
name: lgr

x-service: &service
  restart: unless-stopped
  depends_on:
    zenoh: {condition: service_healthy}
  volumes:
    - ./secrets:/secrets:ro

x-env: &env
  LGR_ZENOH_MODE: client
  LGR_ZENOH_CONNECT: ${LGR_ZENOH_CONNECT}
  LGR_ZENOH_TLS_CA: /secrets/ca.pem
  LGR_ROBOT_ID: ${LGR_ROBOT_ID}
  LGR_LOG_LEVEL: ${LGR_LOG_LEVEL}

# One Dockerfile for every image (./Dockerfile); the build arguments say which service it carries.
x-navigator-image: &navigator-image          # also the router's and the evaluator's (apps/lgr-eval)
  {context: ., args: {SERVICE: navigator, APP: apps/lgr-eval}}
x-ranker-image: &ranker-image                 # the API (its default command) and the workers
  {context: ., args: {SERVICE: ranker, TORCH: "torch==2.13.0", COMMAND: "ranker api --host 0.0.0.0 --port 8751"}}

x-health: &health
  interval: 10s
  timeout: 10s
  start_period: 30s
  retries: 3

services:
  zenoh:                                      # zenoh-python in router mode, configured like a service
    build: *navigator-image
    command: ["lgr", "router"]
    env_file: [secrets/router.env]
    environment:
      LGR_ZENOH_LISTEN: tls/0.0.0.0:7447
      LGR_ZENOH_TLS_CA: /secrets/ca.pem
      LGR_ZENOH_TLS_CERT: /secrets/router.pem
      LGR_ZENOH_TLS_KEY: /secrets/router.key
      LGR_ZENOH_USERS_FILE: /secrets/users.txt
      LGR_ZENOH_ACCESS_CONTROL: "true"
      LGR_ROBOT_ID: ${LGR_ROBOT_ID}
      LGR_LOG_LEVEL: ${LGR_LOG_LEVEL}
    ports: ["${ZENOH_PORT}:7447"]            # robots and remote services join here (TLS + credentials)
    volumes:
      - ./secrets:/secrets:ro
    restart: unless-stopped
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), timeout=4)"]

  redis:
    image: redis:${REDIS_VERSION}
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    restart: unless-stopped
    healthcheck:
      <<: *health
      test: ["CMD", "redis-cli", "ping"]

  simulator:
    <<: *service
    build: {context: ., args: {SERVICE: simulator, APT: "libgl1 libegl1"}}
    command: ["lgr", "simulator"]
    env_file: [secrets/simulator.env]      # LGR_ZENOH_USER, LGR_ZENOH_PASSWORD
    environment:
      <<: *env
      LGR_ZENOH_TLS_CERT: /secrets/simulator.pem
      LGR_ZENOH_TLS_KEY: /secrets/simulator.key
    healthcheck:
      <<: *health
      test: ["CMD", "lgr", "status", "--service", "simulator", "--here", "--wait", "5"]

  perception:
    <<: *service
    build: {context: ., args: {SERVICE: perception, TORCH: "torch==2.13.0"}}
    command: ["lgr", "perception"]
    env_file: [secrets/perception.env]      # LGR_ZENOH_USER, LGR_ZENOH_PASSWORD
    environment:
      <<: *env
      LGR_ZENOH_TLS_CERT: /secrets/perception.pem
      LGR_ZENOH_TLS_KEY: /secrets/perception.key
    healthcheck:
      <<: *health
      test: ["CMD", "lgr", "status", "--service", "perception", "--here", "--wait", "5"]

  mapper:
    <<: *service
    build: {context: ., args: {SERVICE: mapper}}
    command: ["lgr", "mapper"]
    env_file: [secrets/mapper.env]      # LGR_ZENOH_USER, LGR_ZENOH_PASSWORD, LGR_RANKER_AUTH_TOKEN
    environment:
      <<: *env
      LGR_ZENOH_TLS_CERT: /secrets/mapper.pem
      LGR_ZENOH_TLS_KEY: /secrets/mapper.key
      LGR_REDIS_URL: ${LGR_REDIS_URL}         # snapshots: a restarted mapper resumes its episodes
      LGR_RANKER_URL: ${LGR_RANKER_URL}
    depends_on:
      zenoh: {condition: service_healthy}
      redis: {condition: service_healthy}
      ranker-api: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: ["CMD", "lgr", "status", "--service", "mapper", "--here", "--wait", "5"]

  ranker-api:
    <<: *service
    build: *ranker-image
    command: ["lgr", "ranker", "api", "--host", "0.0.0.0", "--port", "8751"]
    env_file: [secrets/ranker.env]      # LGR_ZENOH_USER, LGR_ZENOH_PASSWORD, LGR_RANKER_AUTH_TOKEN
    environment:
      <<: *env
      LGR_ZENOH_TLS_CERT: /secrets/ranker.pem
      LGR_ZENOH_TLS_KEY: /secrets/ranker.key
      LGR_REDIS_URL: ${LGR_REDIS_URL}
    ports: ["${RANKER_PORT}:8751"]           # POST /v1/rank needs the bearer token of secrets/ranker.env
    depends_on:
      zenoh: {condition: service_healthy}
      redis: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8751/readyz', timeout=4)"]

  ranker-worker:                              # scalable: no container name, no host port
    <<: *service
    build: *ranker-image
    command: ["lgr", "ranker", "worker"]
    env_file: [secrets/ranker.env]      # LGR_ZENOH_USER, LGR_ZENOH_PASSWORD, LGR_RANKER_AUTH_TOKEN
    environment:
      <<: *env
      LGR_ZENOH_TLS_CERT: /secrets/ranker.pem
      LGR_ZENOH_TLS_KEY: /secrets/ranker.key
      LGR_REDIS_URL: ${LGR_REDIS_URL}
    depends_on:
      zenoh: {condition: service_healthy}
      redis: {condition: service_healthy}
    healthcheck:
      <<: *health
      test: ["CMD", "lgr", "status", "--service", "ranker-worker", "--here", "--wait", "5"]

  navigator:
    <<: *service
    build: *navigator-image
    command: ["lgr", "navigator"]
    env_file: [secrets/navigator.env]      # LGR_ZENOH_USER, LGR_ZENOH_PASSWORD
    environment:
      <<: *env
      LGR_ZENOH_TLS_CERT: /secrets/navigator.pem
      LGR_ZENOH_TLS_KEY: /secrets/navigator.key
    healthcheck:
      <<: *health
      test: ["CMD", "lgr", "status", "--service", "navigator", "--here", "--wait", "5"]

  evaluator:                                  # one evaluation through the services, then exits
    build: *navigator-image
    command: ["sh", "-c", "exec lgr eval --mode services --house \"$$EVAL_HOUSE\" --episodes \"$$EVAL_EPISODES\" --policies \"$$EVAL_POLICIES\" --seed \"$$EVAL_SEED\" --jobs \"$$EVAL_JOBS\" --out /results"]
    env_file: [secrets/evaluator.env]      # LGR_ZENOH_USER, LGR_ZENOH_PASSWORD
    environment:
      <<: *env
      LGR_ZENOH_TLS_CERT: /secrets/evaluator.pem
      LGR_ZENOH_TLS_KEY: /secrets/evaluator.key
      EVAL_HOUSE: ${EVAL_HOUSE}
      EVAL_EPISODES: ${EVAL_EPISODES}
      EVAL_POLICIES: ${EVAL_POLICIES}
      EVAL_SEED: ${EVAL_SEED}
      EVAL_JOBS: ${EVAL_JOBS}
    volumes:
      - ./data/houses:/data/houses:ro
      - ./results:/results
      - ./secrets:/secrets:ro
    restart: "no"
    healthcheck: {disable: true}              # a one-shot job, not a service
    depends_on:
      simulator: {condition: service_healthy}
      perception: {condition: service_healthy}
      mapper: {condition: service_healthy}
      ranker-api: {condition: service_healthy}
      ranker-worker: {condition: service_healthy}
      navigator: {condition: service_healthy}
