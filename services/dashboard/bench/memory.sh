#!/usr/bin/env bash
# The dashboard's memory over a simulated day (docs/dashboard.md, "Memory"):
# a 24-simulated-hour live run of `lower` at high speed (the built-in city,
# no warm-up, the fleet listening on loopback, its five region nodes and
# amod-dashboard as processes, one event stream held open the whole time),
# the dashboard's resident memory read from its /api/state every 2 s.
# Prints one line per simulated hour and the end; fails if the memory at
# the end is more than 10 % above that after the first simulated hour.
#
#   services/dashboard/bench/memory.sh [SPEED]      (default 300: 4.8 min)
#
# Uses the release binaries of CARGO_TARGET_DIR (default target/); build
# them first: cargo build --release --workspace --bins
set -euo pipefail
cd "$(dirname "$0")/../../.."
speed=${1:-300}
bin="${CARGO_TARGET_DIR:-target}/release"
work=$(mktemp -d)
pids=()
cleanup() {
    for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
    wait 2>/dev/null || true
    rm -rf "$work"
}
trap cleanup EXIT
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
zenoh_port=$(free_port)
http_port=$(free_port)
endpoint="tcp/127.0.0.1:$zenoh_port"
fleet="bench-dashboard-$$"
{
    cat scenarios/builtin.toml
    printf '\n[time]\nwarmup_s = 0.0\nwindow_s = 86400.0\n\n[upper]\nhorizon = 1\n'
} >"$work/day.toml"

"$bin/amod-sim" run --scenario "$work/day.toml" --policy lower --warmup idle --live \
    --speed "$speed" --fleet "$fleet" --listen "$endpoint" --startup-timeout 60 --json \
    >"$work/run.json" 2>"$work/run.log" &
run=$!
pids+=("$run")
for r in 0 1 2 3 4; do
    RUST_LOG=error "$bin/amod-coverage" --scenario "$work/day.toml" --region "$r" --fleet "$fleet" \
        --connect "$endpoint" >/dev/null 2>&1 &
    pids+=($!)
done
RUST_LOG=warn "$bin/amod-dashboard" --scenario "$work/day.toml" --fleet "$fleet" \
    --connect "$endpoint" --http "127.0.0.1:$http_port" 2>"$work/dashboard.log" &
dashboard=$!
pids+=("$dashboard")
# A page's worth of streaming the whole day.
for _ in $(seq 1 100); do
    curl -s -o /dev/null "http://127.0.0.1:$http_port/api/state" && break
    sleep 0.1
done
curl -sN "http://127.0.0.1:$http_port/events" >/dev/null 2>&1 &
pids+=($!)

python3 - "$http_port" "$run" "$work/run.json" <<'PY'
import json, os, sys, time, urllib.request
port, run_pid, report_path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
def state():
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=5) as r:
        return json.load(r)
def running():
    # The run is the shell's child: gone, or a zombie once it has exited.
    try:
        with open(f"/proc/{run_pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
hours, first_hour, last = {}, None, None
start = time.time()
while running():
    try:
        s = state()
    except OSError:
        time.sleep(2)
        continue
    t, rss = s.get("sim_time_s"), s["dashboard"]["rss_bytes"]
    if t is not None and rss is not None:
        hour = int(t // 3600)
        if hour not in hours:
            hours[hour] = rss
            print(f"sim hour {hour:2d}: dashboard RSS {rss / 2**20:6.1f} MiB  "
                  f"(tick {s['tick']}, series {len(s['series']['tick'])} points, "
                  f"{len(s['vehicles'])} vehicles, wall {time.time() - start:5.0f} s)", flush=True)
        if t >= 3600 and first_hour is None:
            first_hour = rss
        last = (t, rss, s)
    time.sleep(2)
if first_hour is None or last is None:
    sys.exit("bench: the run did not pass its first simulated hour")
t, rss, s = last
ratio = rss / first_hour
print(f"end (sim {t / 3600:.2f} h): dashboard RSS {rss / 2**20:.1f} MiB; after the first hour "
      f"{first_hour / 2**20:.1f} MiB; end / first hour = {ratio:.3f}; "
      f"refused {sum(s['dashboard']['rejected'].values())}, streams open {s['dashboard']['clients']}")
try:
    report = json.loads(open(report_path).read().strip().splitlines()[-1])
    print(f"run: {report['ticks']} ticks, answer rate {report['answer_rate']:.4f}, wall {report['wall_s']:.0f} s")
except (OSError, ValueError, IndexError, KeyError):
    pass
if ratio > 1.10:
    sys.exit(f"bench: FAILED: the dashboard's memory grew {100 * (ratio - 1):.1f} % after the first hour")
PY
