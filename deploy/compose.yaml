# amod as separate services: the full hierarchy (policy upper+lower) with
# every node in a container of its own, all clients of one Zenoh router that
# authenticates them (user and password) and lets each role publish only its
# own keys (deploy/README.md, "What the deployment protects against").
#
#   deploy/credentials.sh          # once: deploy/secrets/, never committed
#   docker compose -p amod -f deploy/compose.yaml up --build --exit-code-from fleet fleet
#
# (Naming `fleet` last starts it with everything it depends on but attaches
# only to it, so the one-shot `collect` finishing does not stop the stack.)
# `collect` records the DeePC data first (one to two minutes at the paper's
# T_d = 3000); `fleet` then runs the simulation, prints its metrics as JSON
# and exits, which stops the others. The dashboard serves the live page
# meanwhile (docs/dashboard.md; on http://127.0.0.1:8080/ of the host with
# compose.host.yaml). Variables (with their defaults):
#   AMOD_SCENARIO   scenario file inside the image (scenarios/builtin.toml)
#   AMOD_SEED       seed of the fleet and the requests (1)
#   AMOD_FLEET      deployment name, the key prefix amod/<name>/ (default)
#   AMOD_DATA       host directory of the real data, mounted at /data
#                   (./data; a relative path is taken from this file's
#                   directory; only scenarios with data files need it)
#   AMOD_SECRETS    host directory of the credentials (./secrets)
#   AMOD_DASHBOARD_PORT  the dashboard's port on the host's loopback, with
#                   compose.host.yaml (8080)
# No top-level `name:` (Compose 1.29, Debian's, refuses it): give the project
# name with -p. compose.host.yaml puts every container on the host's network
# (deploy/smoke.sh uses it). tests/tests/deploy.rs runs these very commands
# as local processes, so keep the commands in the list form.

x-amod: &amod
  image: amod:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  volumes:
    - ./zenoh:/etc/amod:ro
    - ${AMOD_SECRETS:-./secrets}:/run/amod/secrets:ro
    - ${AMOD_DATA:-./data}:/data:ro
    - amod-state:/var/lib/amod
  environment:
    RUST_LOG: info
  depends_on:
    router:
      condition: service_started

services:
  router:
    # amod-router: a router session of the zenoh crate amod is built with,
    # reading the same JSON5 as zenohd (deploy/README.md says why not zenohd).
    image: amod:latest
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    restart: on-failure
    command: ["amod-router", "--config", "/etc/amod/router.json5"]
    volumes:
      - ./zenoh:/etc/amod:ro
      - ${AMOD_SECRETS:-./secrets}:/run/amod/secrets:ro
    environment:
      RUST_LOG: info
    # No port published (Compose 1.29 cannot drop one in an override): to
    # reach the router from the host, add compose.host.yaml, which puts
    # every container on the host's network with the router on
    # tcp/127.0.0.1:7447.

  collect:
    <<: *amod
    # Its default seed is the one `amod-sim run` collects its own (cached)
    # data with, so this deployment reproduces the one-process run. It runs
    # the fleet embedded: no Zenoh, no credentials.
    command: ["amod-sim", "collect", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--out", "/var/lib/amod/collected.json"]

  deepc:
    <<: *amod
    restart: on-failure
    # --window: a restarted node resumes the run's rolling window.
    command: ["amod-deepc", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--data", "/var/lib/amod/collected.json", "--window", "/var/lib/amod/deepc-window.json", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5", "--zenoh-user", "deepc", "--zenoh-password-file", "/run/amod/secrets/deepc.password"]
    depends_on:
      router:
        condition: service_started
      collect:
        condition: service_completed_successfully

  region-0:
    <<: *amod
    restart: on-failure
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "0", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5", "--zenoh-user", "region-0", "--zenoh-password-file", "/run/amod/secrets/region-0.password"]

  region-1:
    <<: *amod
    restart: on-failure
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "1", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5", "--zenoh-user", "region-1", "--zenoh-password-file", "/run/amod/secrets/region-1.password"]

  region-2:
    <<: *amod
    restart: on-failure
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "2", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5", "--zenoh-user", "region-2", "--zenoh-password-file", "/run/amod/secrets/region-2.password"]

  region-3:
    <<: *amod
    restart: on-failure
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "3", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5", "--zenoh-user", "region-3", "--zenoh-password-file", "/run/amod/secrets/region-3.password"]

  region-4:
    <<: *amod
    restart: on-failure
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "4", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5", "--zenoh-user", "region-4", "--zenoh-password-file", "/run/amod/secrets/region-4.password"]

  dashboard:
    <<: *amod
    restart: on-failure
    # The live page of the deployment (docs/dashboard.md), on port 8080 of
    # the compose network. No port published, as for the router (Compose
    # 1.29 cannot drop one in an override, and refuses one on the host's
    # network): with compose.host.yaml it serves on the host's loopback,
    # http://127.0.0.1:${AMOD_DASHBOARD_PORT:-8080}/. It only listens: the
    # router lets its user subscribe and refuses every put of it.
    command: ["amod-dashboard", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5", "--zenoh-user", "dashboard", "--zenoh-password-file", "/run/amod/secrets/dashboard.password"]
    environment:
      RUST_LOG: info
      # Inside the container every interface; compose.host.yaml makes it
      # the host's loopback.
      AMOD_DASHBOARD_HTTP: 0.0.0.0:8080

  fleet:
    <<: *amod
    # Waits up to --startup-timeout for the six nodes' liveliness tokens.
    command: ["amod-sim", "run", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--policy", "upper+lower", "--seed", "${AMOD_SEED:-1}", "--fleet", "${AMOD_FLEET:-default}", "--startup-timeout", "120", "--answer-timeout", "30", "--json", "--config", "/etc/amod/client.json5", "--zenoh-user", "fleet", "--zenoh-password-file", "/run/amod/secrets/fleet.password"]
    depends_on:
      router:
        condition: service_started
      deepc:
        condition: service_started
      region-0:
        condition: service_started
      region-1:
        condition: service_started
      region-2:
        condition: service_started
      region-3:
        condition: service_started
      region-4:
        condition: service_started
      # Started with the fleet, so that the page shows the run from its
      # first tick (the fleet does not wait for it).
      dashboard:
        condition: service_started

volumes:
  amod-state:
