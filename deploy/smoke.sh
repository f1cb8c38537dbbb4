#!/usr/bin/env bash
# The compose stack for real, on this machine: Docker Engine and Compose
# from Debian's packages (installed when missing), the stack of
# deploy/compose.yaml on the host's network (compose.host.yaml, every
# endpoint on tcp/127.0.0.1), a short scenario, and these checks:
#
#   1. a lockstep run of the deployment gives the metrics of the same run
#      with every node in one process, nothing degraded or rejected; the
#      dashboard service showed it to its last tick (/api/state: every
#      vehicle, the plan, the nodes alive, nothing refused);
#   2. a client without credentials, or with a wrong password, is refused;
#   3. authenticated clients (region 1's credentials, and the dashboard's,
#      which may only subscribe) publishing the clock, snapshots and
#      request events of fleets of their own on the deployment's keys
#      change nothing: a second lockstep run beside them
#      gives the same metrics, with nothing rejected (the router drops
#      them: no node even sees them);
#   4. in live mode, a region node's process SIGKILLed mid-run is restarted
#      by Docker (restart: on-failure) and rejoins: the run completes and
#      its `degraded` record names the region and the ticks it missed;
#   5. the router's process SIGKILLed is restarted and the stack recovers:
#      the nodes reconnect and a new lockstep run gives the metrics of 1.
#
# Then `down` (containers, network, volume) and the daemon it started is
# stopped. Prints "SKIPPED" and exits 0 only when Docker cannot be
# installed; any failed check exits 1. The binaries are built (release) if
# needed; with them built, it takes 5-10 minutes.
#
#   deploy/smoke.sh          (as root; CI runs it from .ci/run)
#
# Environment: CARGO_TARGET_DIR (where the release binaries are),
# AMOD_SMOKE_KEEP=1 keeps the scratch folder (logs, JSON) for a look,
# AMOD_SMOKE_BUILD=0 takes the release binaries as they are (no cargo).
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(dirname "$here")
cd "$root"
target=${CARGO_TARGET_DIR:-$root/target}
work=$(mktemp -d /tmp/amod-smoke.XXXXXX)
project=amod-smoke
fleet=smoke
started_daemon=
compose=()

log() { echo "smoke: $*" >&2; }
fail() {
    echo "smoke: FAILED: $*" >&2
    exit 1
}
skip() {
    echo "SKIPPED deploy/smoke.sh: $*"
    exit 0
}

cleanup() {
    status=$?
    if [ ${#compose[@]} -gt 0 ] && docker info >/dev/null 2>&1; then
        docker rm -f "$project-intruder" "$project-listener" "$project-live" >/dev/null 2>&1 || true
        "${compose[@]}" down -v --remove-orphans >"$work/down.log" 2>&1 || log "down failed: see $work/down.log"
    fi
    if [ -n "$started_daemon" ]; then
        kill "$started_daemon" 2>/dev/null || true
        for _ in $(seq 1 60); do
            kill -0 "$started_daemon" 2>/dev/null || break
            sleep 0.5
        done
        kill -9 "$started_daemon" 2>/dev/null || true
        log "stopped the Docker daemon it started (PID $started_daemon)"
    fi
    if [ "$status" -ne 0 ] || [ -n "${AMOD_SMOKE_KEEP:-}" ]; then
        log "logs and reports kept in $work"
    else
        rm -rf "$work"
    fi
    exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

# --- Docker: install when missing, start the daemon when none runs --------
have_compose() {
    if command -v docker-compose >/dev/null 2>&1; then
        compose_cmd=(docker-compose)
    elif docker compose version >/dev/null 2>&1; then
        compose_cmd=(docker compose)
    else
        return 1
    fi
}
if ! command -v dockerd >/dev/null 2>&1 || ! command -v docker >/dev/null 2>&1 || ! have_compose; then
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
        skip "Docker is not installed, and installing it needs apt-get as root"
    fi
    log "installing Docker Engine and Compose from Debian's packages (docker.io, docker-compose)"
    if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker.io docker-compose; } >"$work/apt.log" 2>&1; then
        tail -n 5 "$work/apt.log" >&2
        skip "Docker could not be installed from Debian's packages"
    fi
    have_compose || skip "Compose is missing after the install"
fi
if ! docker info >/dev/null 2>&1; then
    log "starting dockerd --storage-driver vfs --iptables=false"
    dockerd --storage-driver vfs --iptables=false >"$work/dockerd.log" 2>&1 &
    started_daemon=$!
    for _ in $(seq 1 120); do
        docker info >/dev/null 2>&1 && break
        kill -0 "$started_daemon" 2>/dev/null || fail "dockerd exited: $(tail -n 3 "$work/dockerd.log")"
        sleep 0.5
    done
    docker info >/dev/null 2>&1 || fail "dockerd does not answer: see $work/dockerd.log"
fi
log "$(docker version --format 'Docker engine {{.Server.Version}}'), ${compose_cmd[*]} $("${compose_cmd[@]}" version --short 2>/dev/null || true)"

# --- The image: host-built, stripped binaries on a base made locally ------
binaries=(amod-sim amod-coverage amod-deepc amod-lp amod-dashboard amod-router)
if [ "${AMOD_SMOKE_BUILD:-1}" != 0 ]; then
    log "building the release binaries (if needed)"
    cargo build --release --locked -q -p sim-driver -p amod-coverage -p amod-deepc -p amod-lp -p amod-dashboard -p amod-router
fi
mkdir -p "$work/image/bin" "$work/base"
for b in "${binaries[@]}"; do
    strip -o "$work/image/bin/$b" "$target/release/$b"
done
cp -r scenarios "$work/image/scenarios"
# The base: the binaries' runtime libraries (and the dynamic loader), as
# `ldd` names them, and the folders a process expects.
libs=$(for b in "${binaries[@]}"; do ldd "$work/image/bin/$b"; done \
    | awk '$2 == "=>" && $3 ~ /^\// { print $3 } $1 ~ /^\// { print $1 }' | sort -u)
for lib in $libs; do
    mkdir -p "$work/base$(dirname "$lib")"
    cp -L "$lib" "$work/base$lib"
done
mkdir -p "$work/base/tmp" "$work/base/etc" "$work/base/var/lib/amod" "$work/base/run" "$work/base/data"
chmod 1777 "$work/base/tmp"
tar -C "$work/base" -cf - . | docker import - amod-base:local >/dev/null
DOCKER_BUILDKIT=0 docker build -q -f deploy/Dockerfile.local --build-arg BASE=amod-base:local \
    -t amod:latest "$work/image" >/dev/null 2>"$work/build.log" || fail "docker build: $(tail -n 5 "$work/build.log")"
log "image amod:latest: $(docker image inspect -f '{{.Size}}' amod:latest | awk '{ printf "%.0f MB", $1 / 1e6 }')"

# --- A short scenario, credentials, a loopback Zenoh configuration --------
mkdir -p "$work/data"
{
    cat scenarios/builtin.toml
    printf '\n[time]\nwarmup_s = 1800.0\nwindow_s = 3600.0\n\n[upper]\nt_d = 400\nt_ini = 3\nhorizon = 2\n'
} >"$work/data/short.toml"
deploy/credentials.sh "$work/secrets" 5 2>/dev/null
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
mkdir -p "$work/zenoh"
for file in router.json5 client.json5; do
    sed "s|tcp/127.0.0.1:7447|tcp/127.0.0.1:$port|" "deploy/zenoh/host/$file" >"$work/zenoh/$file"
done
# No endpoint but the loopback one.
if grep -ho 'tcp/[^"]*' "$work"/zenoh/*.json5 | grep -qv "^tcp/127.0.0.1:$port\$"; then
    fail "an endpoint off loopback is left in $work/zenoh"
fi
dashboard_port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
export AMOD_SCENARIO=/data/short.toml AMOD_DATA="$work/data" AMOD_SECRETS="$work/secrets" \
    AMOD_ZENOH_CONFIG="$work/zenoh" AMOD_FLEET=$fleet AMOD_SEED=1 AMOD_DASHBOARD_PORT=$dashboard_port
compose=("${compose_cmd[@]}" -p "$project" -f deploy/compose.yaml -f deploy/compose.host.yaml)
# A container beside the stack: the same image, network and mounts.
beside() {
    docker run --network host -v "$work/zenoh:/etc/amod:ro" -v "$work/secrets:/run/amod/secrets:ro" \
        -v "$work/data:/data:ro" -e RUST_LOG=info -e NO_COLOR=1 "$@"
}
container() { "${compose[@]}" ps -q "$1"; }
restarts() { docker inspect -f '{{.RestartCount}}' "$(container "$1")"; }
running() { [ "$(docker inspect -f '{{.State.Running}}' "$(container "$1")")" = true ]; }
sigkill() {
    local pid
    pid=$(docker inspect -f '{{.State.Pid}}' "$(container "$1")")
    [ "$pid" -gt 0 ] || fail "$1 has no process"
    kill -9 "$pid"
    log "SIGKILLed $1's process (host PID $pid)"
}
# Waits until service $1 has been restarted more than $2 times and runs.
wait_restarted() {
    for _ in $(seq 1 120); do
        if [ "$(restarts "$1")" -gt "$2" ] && running "$1"; then
            log "$1 restarted by Docker (restart count $(restarts "$1"))"
            return 0
        fi
        sleep 0.5
    done
    fail "$1 was not restarted (restart count $(restarts "$1"))"
}
# The fleet's run as the compose service, to completion; its JSON in $1.
fleet_run() {
    "${compose[@]}" up -d --no-deps --force-recreate fleet >>"$work/compose.log" 2>&1
    local id status
    id=$(container fleet)
    status=$(timeout 900 docker wait "$id") || fail "the fleet did not finish"
    docker logs "$id" >"$1" 2>"$1.log"
    [ "$status" = 0 ] || fail "the fleet exited with $status: $(tail -n 5 "$1.log")"
}
# Compares two reports; $3 names the check. Timing keys aside.
same_metrics() {
    python3 - "$1" "$2" "$3" <<'EOF'
import json, sys
def load(path):
    with open(path) as f:
        report = json.loads(f.read().strip().splitlines()[-1])
    timing = lambda k: k in ("wall_s", "sum_u") or k.endswith("_ms") or k.endswith("_us")
    return {k: v for k, v in report.items() if not timing(k)}
a, b = load(sys.argv[1]), load(sys.argv[2])
diff = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
if diff:
    for k in diff:
        print(f"  {k}: {a.get(k)!r} != {b.get(k)!r}", file=sys.stderr)
    sys.exit(f"smoke: FAILED: {sys.argv[3]}: the reports differ")
if b.get("degraded"):
    sys.exit(f"smoke: FAILED: {sys.argv[3]}: degraded {b['degraded']!r}")
# Every node heard is listed, with nothing refused as an empty map.
refused = {node: counts for node, counts in (b.get("rejections") or {}).items() if counts}
if refused:
    sys.exit(f"smoke: FAILED: {sys.argv[3]}: rejections {refused!r}")
moved = sum(sum(row) for row in b["relocations"])
print(f"smoke: {sys.argv[3]}: answer rate {b['answer_rate']:.4f}, {moved} vehicles sent to "
      f"other regions, {b['targets_applied']} targets applied, nothing degraded or rejected",
      file=sys.stderr)
EOF
}

# --- 1. The stack, a lockstep run, the embedded run -----------------------
log "the embedded run (every node in one process)"
AMOD_DATA_DIR="$work/data" "$target/release/amod-sim" run --scenario "$work/data/short.toml" \
    --policy upper+lower --seed 1 --json >"$work/embedded.json" 2>"$work/embedded.log" \
    || fail "the embedded run: $(tail -n 3 "$work/embedded.log")"
log "up: router, collect, deepc, region-0..4, fleet"
"${compose[@]}" up -d --no-build >>"$work/compose.log" 2>&1 || fail "up: $(tail -n 5 "$work/compose.log")"
id=$(container fleet)
status=$(timeout 900 docker wait "$id") || fail "the fleet did not finish"
docker logs "$id" >"$work/lockstep.json" 2>"$work/lockstep.log"
[ "$status" = 0 ] || fail "the fleet exited with $status: $(tail -n 5 "$work/lockstep.log")"
same_metrics "$work/embedded.json" "$work/lockstep.json" "1. the deployment's lockstep run = the embedded run"
# The dashboard service watched that run: its last view is the run's end.
python3 - "$dashboard_port" "$fleet" "$work/lockstep.json" <<'EOF'
import json, sys, urllib.request
port, fleet, report_path = sys.argv[1], sys.argv[2], sys.argv[3]
try:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=10) as r:
        state = json.load(r)
except OSError as e:
    sys.exit(f"smoke: FAILED: 1. the dashboard does not serve on 127.0.0.1:{port}: {e}")
with open(report_path) as f:
    report = json.loads(f.read().strip().splitlines()[-1])
alive = sorted(n["node"] for n in state["nodes_alive"] if n["alive"])
want = ["coverage/%d" % r for r in range(5)] + ["deepc/0"]
problems = []
if state["fleet"] != fleet:
    problems.append(f"fleet {state['fleet']!r}")
if len(state["vehicles"]) != report["vehicles"]:
    problems.append(f"{len(state['vehicles'])} vehicles shown of {report['vehicles']}")
if state["tick"] != report["ticks"]:
    problems.append(f"tick {state['tick']} of {report['ticks']}")
if not set(want) <= set(alive):
    problems.append(f"alive {alive}")
if state["last_plan"] is None:
    problems.append("no plan")
if state["dashboard"]["rejected"]:
    problems.append(f"refused {state['dashboard']['rejected']}")
if problems:
    sys.exit("smoke: FAILED: 1. the dashboard service: " + "; ".join(problems))
print(f"smoke: 1. the dashboard service showed the run to its last tick {state['tick']}: "
      f"{len(state['vehicles'])} vehicles, plan of step {state['last_plan']['step']} "
      f"({state['last_plan']['status']}), alive {alive}, nothing refused", file=sys.stderr)
EOF

# --- 2. Strangers ---------------------------------------------------------
printf 'not-the-password\n' >"$work/wrong.password"
if beside --rm amod:latest amod-coverage --scenario /data/short.toml --region 0 --fleet $fleet \
    --config /etc/amod/client.json5 >"$work/stranger.out" 2>"$work/stranger.log"; then
    fail "a client without credentials was let in"
fi
log "2. a client without credentials is refused: $(grep '^error:' "$work/stranger.log" | tail -n 1 | cut -c1-120)"
if beside --rm -v "$work/wrong.password:/wrong.password:ro" amod:latest amod-coverage \
    --scenario /data/short.toml --region 0 --fleet $fleet --config /etc/amod/client.json5 \
    --zenoh-user region-0 --zenoh-password-file /wrong.password >"$work/wrong.out" 2>"$work/wrong.log"; then
    fail "a client with a wrong password was let in"
fi
log "2. a client with a wrong password is refused: $(grep '^error:' "$work/wrong.log" | tail -n 1 | cut -c1-120)"

# --- 3. An authenticated intruder on other roles' keys --------------------
beside -d --name "$project-intruder" amod:latest amod-sim run --scenario /data/short.toml \
    --policy lower --live --speed 20 --fleet $fleet --startup-timeout 60 --json \
    --config /etc/amod/client.json5 --zenoh-user region-1 \
    --zenoh-password-file /run/amod/secrets/region-1.password >/dev/null
# The dashboard's credentials are subscribe-only: the same fleet, as it.
beside -d --name "$project-listener" amod:latest amod-sim run --scenario /data/short.toml \
    --policy lower --live --speed 20 --fleet $fleet --startup-timeout 60 --json \
    --config /etc/amod/client.json5 --zenoh-user dashboard \
    --zenoh-password-file /run/amod/secrets/dashboard.password >/dev/null
sleep 5
for intruder in "$project-intruder" "$project-listener"; do
    [ "$(docker inspect -f '{{.State.Running}}' "$intruder")" = true ] \
        || fail "$intruder did not start: $(docker logs "$intruder" 2>&1 | tail -n 3)"
done
fleet_run "$work/attacked.json"
[ "$(docker inspect -f '{{.State.Running}}' "$project-intruder")" = true ] \
    || fail "the intruder stopped before the run ended: $(docker logs "$project-intruder" 2>&1 | tail -n 3)"
docker logs "$project-intruder" >"$work/intruder.log" 2>&1
docker logs "$project-listener" >"$work/listener.log" 2>&1
docker rm -f "$project-intruder" "$project-listener" >/dev/null
same_metrics "$work/lockstep.json" "$work/attacked.json" \
    "3. a run beside clients of region 1 and of the dashboard publishing clock, snapshots and events"

# --- 4. Live: a region node SIGKILLed, restarted, rejoining ---------------
before=$(restarts region-2)
"${compose[@]}" run -d --no-deps --name "$project-live" fleet amod-sim run \
    --scenario /data/short.toml --policy upper+lower --seed 1 --fleet $fleet --live --speed 40 \
    --startup-timeout 120 --json --config /etc/amod/client.json5 --zenoh-user fleet \
    --zenoh-password-file /run/amod/secrets/fleet.password >>"$work/compose.log" 2>&1
sleep 20
sigkill region-2
wait_restarted region-2 "$before"
status=$(timeout 600 docker wait "$project-live") || fail "the live run did not finish"
docker logs "$project-live" >"$work/live.json" 2>"$work/live.log"
[ "$status" = 0 ] || fail "the live run exited with $status: $(tail -n 5 "$work/live.log")"
python3 - "$work/live.json" <<'EOF'
import json, sys
with open(sys.argv[1]) as f:
    report = json.loads(f.read().strip().splitlines()[-1])
spans = [d for d in report.get("degraded", []) if d["role"] == "region/2"]
if not spans:
    sys.exit(f"smoke: FAILED: 4. the killed region is not in degraded: {report.get('degraded')!r}")
open_spans = [d for d in spans if d.get("to_tick") is None]
if open_spans:
    sys.exit(f"smoke: FAILED: 4. region 2 never rejoined: {spans!r}")
print(f"smoke: 4. live run with region 2 killed: answer rate {report['answer_rate']:.4f}; "
      f"degraded {spans!r}; rejoined", file=sys.stderr)
EOF

# --- 5. The router SIGKILLed, restarted; the stack recovers ---------------
before=$(restarts router)
sigkill router
wait_restarted router "$before"
sleep 3
fleet_run "$work/after-router.json"
same_metrics "$work/lockstep.json" "$work/after-router.json" \
    "5. a lockstep run after the router's restart"

log "down"
"${compose[@]}" down -v --remove-orphans >>"$work/compose.log" 2>&1
compose=()
echo "smoke: PASSED (deploy/smoke.sh: the compose stack, credentials, access control, a region node and the router SIGKILLed)"
