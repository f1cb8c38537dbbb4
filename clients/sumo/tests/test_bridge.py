"""The SUMO bridge against our nodes: 10 simulated minutes of SUMO as the
fleet, without control and under the region nodes, on the exported
built-in city (and on the paper's Shenzhen network with $AMOD_DATA_DIR).

Needs eclipse-sumo and traci (skipped, saying so, without) and the amod
binaries in $AMOD_BIN (e.g. target/debug after `cargo test --workspace`).
"""

import csv
import importlib.util
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import unittest

REPO = pathlib.Path(__file__).resolve().parents[3]
BIN = os.environ.get("AMOD_BIN")
DATA = os.environ.get("AMOD_DATA_DIR")
HAVE_SUMO = all(importlib.util.find_spec(m) is not None for m in ("sumo", "traci", "sumolib"))
HAVE_LIBSUMO = importlib.util.find_spec("libsumo") is not None
# What a run's summary holds beyond its results: wall times and speeds.
TIMINGS = ("wall_s", "time_s", "ms_per_sumo_step", "control_share", "sim_s_per_wall_s")
MINUTES = 10


def requests_before(city: pathlib.Path, seconds: float) -> int:
    with open(city / "requests.csv", newline="") as file:
        return sum(float(row["issue_s"]) < seconds for row in csv.DictReader(file))


@unittest.skipUnless(HAVE_SUMO, "SKIPPED: eclipse-sumo, traci and sumolib are not installed "
                                "(pip install ./clients/python ./clients/sumo)")
@unittest.skipUnless(BIN, "SKIPPED: set AMOD_BIN to the directory of amod-sim and amod-coverage")
class SumoDrivesOurNodesControl(unittest.TestCase):
    def setUp(self):
        self.dir = pathlib.Path(tempfile.mkdtemp(prefix="amod-sumo-"))

    def tearDown(self):
        shutil.rmtree(self.dir, ignore_errors=True)

    def export(self, scenario: pathlib.Path, *extra: str) -> pathlib.Path:
        out = self.dir / scenario.stem
        subprocess.run([str(pathlib.Path(BIN) / "amod-sim"), "network", "--scenario", str(scenario),
                        "--export", str(out), *extra],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return out

    def amod_sumo(self, *args: str) -> dict:
        done = subprocess.run([sys.executable, "-m", "amod_sumo", *args], check=False,
                              capture_output=True, text=True, timeout=900)
        self.assertEqual(done.returncode, 0, done.stderr[-3000:])
        return json.loads(done.stdout.strip().splitlines()[-1])

    def run_both(self, scenario: pathlib.Path, *node_args: str) -> tuple[pathlib.Path, dict]:
        city = self.export(scenario, *node_args)
        built = self.amod_sumo("net", "--city", str(city))
        nodes = sum(1 for _ in json.loads((city / "regions.json").read_text())["nodes"])
        self.assertEqual(built["junctions"], nodes, "every city node is a SUMO junction")
        hours = f"{MINUTES / 60:.6f}"
        issued = requests_before(city, MINUTES * 60)
        none = self.amod_sumo("run", "--city", str(city), "--policy", "none", "--hours", hours)
        lower = self.amod_sumo("run", "--city", str(city), "--policy", "lower", "--hours", hours,
                               "--spawn", BIN, "--scenario", str(scenario), *node_args)
        for summary in (none, lower):
            print(f"\n  SUMO bridge, {scenario.stem}, {summary['policy']}, {MINUTES} min: "
                  f"{json.dumps(summary)}", file=sys.stderr)
            # The replayed stream, every request of the window settled.
            self.assertEqual(summary["issued"], issued)
            self.assertEqual(summary["answered"] + summary["cancelled"], issued)
            self.assertEqual(summary["unsettled"], 0)
            self.assertEqual(summary["picked_up"], summary["answered"])
            self.assertGreater(summary["answer_rate"], 0.5)
            self.assertEqual(summary["sumo"]["command_errors"], 0)
            self.assertEqual(summary["sumo"]["reinserted"], 0)
            t = summary["targets"]
            self.assertEqual(t["received"], t["refused"] + t["skipped"] + t["applied"])
            self.assertEqual(t["applied"], t["stays"] + t["at_target"] + t["kept"] + t["moves"])
            self.assertLessEqual(t["reached"] + t["interrupted"] + t["superseded"], t["moves"])
        self.assertEqual(none["targets"]["received"], 0)
        # Lockstep: every tick answered by every region; targets applied as
        # SUMO routes and reached in SUMO; nothing refused either way.
        self.assertEqual(lower["ticks_answered"], lower["ticks"])
        self.assertGreater(lower["targets"]["applied"], 0)
        self.assertGreater(lower["targets"]["reached"], 0)
        self.assertEqual(lower["targets"]["refused"], 0)
        self.assertEqual(lower["rejected_by_nodes"], 0)
        self.assertEqual(lower["refused_here"], 0)
        return city, lower

    def test_ten_minutes_on_the_builtin_city(self):
        scenario = REPO / "scenarios" / "builtin.toml"
        city, lower = self.run_both(scenario)
        if not HAVE_LIBSUMO:
            print("\n  SKIPPED the in-process run: libsumo is not installed (pip install libsumo==1.28.0)",
                  file=sys.stderr)
            return
        # SUMO in-process is the same simulation: the same summary.
        again = self.amod_sumo("run", "--city", str(city), "--policy", "lower", "--hours",
                               f"{MINUTES / 60:.6f}", "--spawn", BIN, "--scenario", str(scenario),
                               "--libsumo")
        print(f"\n  the same with libsumo: wall {again['wall_s']} s against {lower['wall_s']} s",
              file=sys.stderr)
        strip = lambda summary: {k: v for k, v in summary.items() if k not in TIMINGS}
        self.assertEqual(strip(again), strip(lower))

    def test_a_warm_up_runs_the_data_collection_policy_then_none_waits_for_nobody(self):
        scenario = REPO / "scenarios" / "builtin.toml"
        city = self.export(scenario, "--set", "time.warmup_s=1200")  # two upper steps
        summary = self.amod_sumo("run", "--city", str(city), "--policy", "none", "--warmup", "--hours",
                                 f"{MINUTES / 60:.6f}", "--spawn", BIN, "--scenario", str(scenario))
        print(f"\n  SUMO bridge, none after a warm-up: {json.dumps(summary)}", file=sys.stderr)
        # The warm-up's 40 ticks in lockstep with the stand-ins, then none.
        self.assertEqual(summary["warmup_s"], 1200.0)
        self.assertEqual((summary["ticks_waited"], summary["ticks_answered"]), (40, 40))
        self.assertGreater(summary["ticks"], 40 + MINUTES * 2)
        self.assertGreater(summary["targets"]["applied"], 0)
        # The random plan of the upper step that ends inside the warm-up
        # (tick 21); the stand-in planner is silent after it.
        self.assertEqual(summary["plans"], {"SOLVED": 1})
        self.assertEqual(summary["issued"], requests_before(city, 1200 + MINUTES * 60)
                         - requests_before(city, 1200))
        self.assertEqual(summary["unsettled"], 0)

    @unittest.skipUnless(DATA, "SKIPPED: set AMOD_DATA_DIR for the paper's Shenzhen network")
    def test_ten_minutes_on_the_papers_network(self):
        self.run_both(REPO / "scenarios" / "shenzhen-paper.toml", "--data-dir", DATA)


if __name__ == "__main__":
    unittest.main()
