# syntax=docker/dockerfile:1
# One image with every amod binary: amod-sim (the fleet simulator and the
# experiment runner), amod-coverage, amod-deepc and amod-lp, plus the
# scenario files. Build from the repository root:
#
#   docker build -f deploy/Dockerfile -t amod .
#
# (compose.yaml does this.) Nothing needs a system protoc: the .proto files
# are compiled by a pure-Rust build dependency.

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
# The registry and the target folder are BuildKit caches: a change to the
# sources rebuilds only what it touches, not zenoh and the rest.
RUN --mount=type=cache,target=/usr/local/cargo/registry \
    --mount=type=cache,target=/src/target \
    cargo build --release --locked \
        -p sim-driver -p amod-coverage -p amod-deepc -p amod-lp \
    && mkdir /out \
    && cp target/release/amod-sim target/release/amod-coverage \
          target/release/amod-deepc target/release/amod-lp /out/

FROM debian:bookworm-slim
COPY --from=build /out/ /usr/local/bin/
COPY scenarios /amod/scenarios
WORKDIR /amod
# Real data (the Shenzhen scenario) is mounted here; the built-in city needs none.
ENV AMOD_DATA_DIR=/data \
    RUST_LOG=info
CMD ["amod-sim", "--help"]
