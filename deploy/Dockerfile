# One image with every amod binary: amod-sim (the fleet simulator and the
# experiment runner), amod-coverage, amod-deepc, amod-lp, amod-dashboard
# and amod-router (the deployment's Zenoh router), plus the scenario files. Build from the
# repository root:
#
#   docker build -f deploy/Dockerfile -t amod .
#
# (compose.yaml does this.) Nothing needs a system protoc: the .proto files
# are compiled by a pure-Rust build dependency. Plain Dockerfile syntax, no
# BuildKit-only features, so that Docker 20.10's classic builder (Debian
# bookworm's docker.io) builds it too. The base images are arguments:
#
#   docker build --build-arg RUST_IMAGE=… --build-arg RUNTIME_IMAGE=… …
#
# deploy/smoke.sh does not use this file: on a machine that cannot pull
# images it puts host-built binaries on a local base (Dockerfile.local).

ARG RUST_IMAGE=rust:1.95-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

FROM ${RUST_IMAGE} AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked \
        -p sim-driver -p amod-coverage -p amod-deepc -p amod-lp -p amod-dashboard -p amod-router \
    && mkdir /out \
    && cd target/release \
    && cp amod-sim amod-coverage amod-deepc amod-lp amod-dashboard amod-router /out/ \
    && strip /out/*

FROM ${RUNTIME_IMAGE}
COPY --from=build /out/ /usr/local/bin/
COPY scenarios /amod/scenarios
WORKDIR /amod
# Real data (the Shenzhen scenario) is mounted here; the built-in city needs none.
ENV AMOD_DATA_DIR=/data \
    RUST_LOG=info
CMD ["amod-sim", "--help"]
