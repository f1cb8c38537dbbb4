#!/usr/bin/env bash
# Writes services/deepc/core/bench/fixture-builtin.json, the instances of
# `cargo bench -p amod-deepc-core`: the built-in city's collected data at the
# paper's size (T_d = 3000 upper steps, `amod-sim collect`'s default seed) and
# the consecutive DeePC instances of one `upper+lower` run on it (seed 1,
# a 10-hour evaluation window: 70 upper steps, each solved by Clarabel as in
# every committed result), as the DeePC node solved them
# (`--deepc-record-instances`).
#
#   services/deepc/core/bench/record-fixture.sh [OUT]
#
# Takes ~10 minutes from nothing (collecting the data is most of it; a cached
# collection under ~/.cache/amod is reused). Deterministic: the same commit
# writes the same file.
set -euo pipefail
root=$(git -C "$(dirname "$0")" rev-parse --show-toplevel)
out=${1:-$root/services/deepc/core/bench/fixture-builtin.json}
cd "$root"
cargo build --release -q -p sim-driver
bin=${CARGO_TARGET_DIR:-$root/target}/release/amod-sim
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The built-in scenario with a longer evaluation window (the collection
# ignores the window, so the cached data of scenarios/builtin.toml serves).
{ cat scenarios/builtin.toml; printf '\n[time]\nwindow_s = 36000.0\n'; } >"$work/builtin-long.toml"
"$bin" collect --scenario "$work/builtin-long.toml" --out "$work/data.json" >&2
"$bin" run --scenario "$work/builtin-long.toml" --policy upper+lower --seed 1 \
    --deepc-record-instances "$work/instances.jsonl" --json >"$work/run.json"
python3 - "$work/data.json" "$work/instances.jsonl" "$out" <<'PY'
import json, sys

data_path, instances_path, out_path = sys.argv[1:]
data = json.load(open(data_path))
lines = [json.loads(line) for line in open(instances_path) if line.strip()]
header, instances = lines[0], lines[1:]
assert header["format"] == "amod-deepc-instances", header
sample = lambda s: s["u"] + s["w_o"] + s["w_d"] + s["y"]
# Consecutive instances share all but one past step: keep each step once.
past = {}
for inst in instances:
    for s in inst["past"]:
        past[s["step"]] = sample(s)
fixture = {
    "format": "amod-deepc-fixture",
    "version": 1,
    "made_by": "services/deepc/core/bench/record-fixture.sh",
    "scenario": data["scenario"],
    "dims": header["dims"],
    "weights": header["weights"],
    "sample_layout": "u (R x R row-major), w_o (R), w_d (R), y (R)",
    "data": [sample(s) for s in data["steps"]],
    "past_steps": {str(k): v for k, v in sorted(past.items())},
    "instances": [
        {
            "step": inst["step"],
            "past": [s["step"] for s in inst["past"]],
            "requests_from": inst["requests_from"],
            "requests_to": inst["requests_to"],
            "empty": inst["empty"],
        }
        for inst in instances
    ],
}
with open(out_path, "w") as f:
    json.dump(fixture, f, separators=(",", ":"))
    f.write("\n")
print(f"{out_path}: {len(fixture['data'])} data steps, {len(instances)} instances "
      f"(steps {instances[0]['step']}..{instances[-1]['step']})", file=sys.stderr)
PY
