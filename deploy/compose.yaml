# amod as separate services: the full hierarchy (policy upper+lower) with
# every node in a container of its own, all clients of one Zenoh router.
#
#   docker compose -f deploy/compose.yaml up --build --exit-code-from fleet fleet
#
# (Naming `fleet` last starts it with everything it depends on but attaches
# only to it, so the one-shot `collect` finishing does not stop the stack.)
# `collect` records the DeePC data first (one to two minutes at the paper's
# T_d = 3000); `fleet` then runs the simulation, prints its metrics as JSON
# and exits, which stops the others. Variables (with their defaults):
#   AMOD_SCENARIO   scenario file inside the image (scenarios/builtin.toml)
#   AMOD_SEED       seed of the fleet and the requests (1)
#   AMOD_FLEET      deployment name, the key prefix amod/<name>/ (default)
#   AMOD_DATA       host directory of the real data, mounted at /data
#                   (./data; a relative path is taken from this file's
#                   directory; only scenarios with data files need it)
# See deploy/README.md. tests/tests/deploy.rs runs these very commands as
# local processes around an in-process router, so keep the commands in the
# list form.

name: amod

x-amod: &amod
  image: amod:latest
  build:
    context: ..
    dockerfile: deploy/Dockerfile
  volumes:
    - ./zenoh:/etc/amod:ro
    - ${AMOD_DATA:-./data}:/data:ro
    - amod-state:/var/lib/amod
  environment:
    RUST_LOG: info
  depends_on:
    router:
      condition: service_started

services:
  router:
    # The Zenoh router; its version matches the zenoh crate amod is built with.
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh:/etc/zenoh:ro
    # On the host's loopback only: the router takes any client, unauthenticated.
    ports:
      - "127.0.0.1:7447:7447"

  collect:
    <<: *amod
    # Its default seed is the one `amod-sim run` collects its own (cached)
    # data with, so this deployment reproduces the one-process run.
    command: ["amod-sim", "collect", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--out", "/var/lib/amod/collected.json"]

  deepc:
    <<: *amod
    command: ["amod-deepc", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--data", "/var/lib/amod/collected.json", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5"]
    depends_on:
      router:
        condition: service_started
      collect:
        condition: service_completed_successfully

  region-0:
    <<: *amod
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "0", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5"]

  region-1:
    <<: *amod
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "1", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5"]

  region-2:
    <<: *amod
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "2", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5"]

  region-3:
    <<: *amod
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "3", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5"]

  region-4:
    <<: *amod
    command: ["amod-coverage", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--region", "4", "--expect-plan", "--fleet", "${AMOD_FLEET:-default}", "--config", "/etc/amod/client.json5"]

  fleet:
    <<: *amod
    # Waits up to --startup-timeout for the six nodes' liveliness tokens.
    command: ["amod-sim", "run", "--scenario", "${AMOD_SCENARIO:-scenarios/builtin.toml}", "--policy", "upper+lower", "--seed", "${AMOD_SEED:-1}", "--fleet", "${AMOD_FLEET:-default}", "--startup-timeout", "120", "--answer-timeout", "60", "--json", "--config", "/etc/amod/client.json5"]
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

volumes:
  amod-state:
