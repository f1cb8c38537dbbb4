# An override for machines whose containers must stay on the host's
# network (deploy/smoke.sh uses it):
#
#   docker compose -p amod -f deploy/compose.yaml -f deploy/compose.host.yaml up ...
#
# Every container shares the host's network, and the Zenoh configuration
# comes from AMOD_ZENOH_CONFIG (default zenoh/host/), a directory with a
# router.json5 and a client.json5 whose every endpoint is
# tcp/127.0.0.1:PORT (7447 in zenoh/host/; smoke.sh writes its own with a
# free port): with multicast scouting and gossip off there, no traffic
# leaves the loopback interface, and a process on the host joins the
# deployment on tcp/127.0.0.1:7447.

x-host: &host
  network_mode: host
  volumes:
    - ${AMOD_ZENOH_CONFIG:-./zenoh/host}:/etc/amod:ro

services:
  router:
    <<: *host
  collect:
    <<: *host
  deepc:
    <<: *host
  region-0:
    <<: *host
  region-1:
    <<: *host
  region-2:
    <<: *host
  region-3:
    <<: *host
  region-4:
    <<: *host
  fleet:
    <<: *host
  dashboard:
    <<: *host
    environment:
      RUST_LOG: info
      # On the host's network: its loopback only.
      AMOD_DASHBOARD_HTTP: 127.0.0.1:${AMOD_DASHBOARD_PORT:-8080}
