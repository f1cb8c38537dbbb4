"""The example fleet against our nodes (their binaries in $AMOD_BIN, e.g.
target/debug after `cargo test --workspace`; skipped, saying so, without)."""

import json
import os
import pathlib
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import unittest

from amod_client.city import City

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parent.parent.parent
EXAMPLE = HERE.parent / "examples" / "fleet.py"
BIN = os.environ.get("AMOD_BIN")


def binary(name: str) -> str:
    return str(pathlib.Path(BIN) / name)


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def two_region_scenario(path: pathlib.Path) -> None:
    """The built-in city in 2 regions, with a small DeePC (T_ini 2, N 1): a
    short recording is enough to plan from."""
    text = (REPO / "scenarios" / "builtin.toml").read_text()
    two = "[regions]\ncount = 2\nphi_o = [0.5, 0.5]\nphi_d = [0.5, 0.5]\n\n"
    text = re.sub(r"^\[regions\].*?(?=^\[)", two, text, flags=re.S | re.M)
    path.write_text(text + "\n[upper]\nt_ini = 2\nhorizon = 1\n")


NEEDED = ("amod-sim", "amod-coverage", "amod-deepc")


def missing_binaries() -> str | None:
    """Why the tests cannot run here (no AMOD_BIN, or binaries not built),
    or None. With AMOD_REQUIRE_ALL set (CI), that is a failure instead."""
    if not BIN:
        return f"set AMOD_BIN to the directory of {', '.join(NEEDED)}"
    absent = [name for name in NEEDED if not (pathlib.Path(BIN) / name).is_file()]
    if absent:
        return (f"{', '.join(absent)} not in AMOD_BIN={BIN} "
                "(built by `cargo test --workspace`)")
    return None


MISSING = missing_binaries()
if MISSING and os.environ.get("AMOD_REQUIRE_ALL"):
    raise RuntimeError(f"AMOD_REQUIRE_ALL is set, yet {MISSING}")


@unittest.skipIf(MISSING, f"SKIPPED: {MISSING}")
class AgainstTheNodes(unittest.TestCase):
    def setUp(self):
        self.dir = pathlib.Path(tempfile.mkdtemp(prefix="amod-py-"))
        self.procs: list[subprocess.Popen] = []

    def tearDown(self):
        for p in self.procs:
            p.kill()
            p.wait()
        shutil.rmtree(self.dir, ignore_errors=True)

    def export(self, scenario: pathlib.Path, name: str) -> pathlib.Path:
        out = self.dir / name
        subprocess.run([binary("amod-sim"), "network", "--scenario", str(scenario), "--export", str(out)],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return out

    def start(self, name: str, *args: str) -> None:
        env = dict(os.environ, RUST_LOG="warn")
        self.procs.append(subprocess.Popen([binary(name), *args], env=env, stdout=subprocess.DEVNULL))

    def fleet(self, city: pathlib.Path, endpoint: str, fleet: str, *args: str) -> dict:
        done = subprocess.run(
            [sys.executable, str(EXAMPLE), "--city", str(city), "--fleet", fleet, "--listen", endpoint, *args],
            check=False, capture_output=True, text=True, timeout=600)
        self.assertEqual(done.returncode, 0, done.stderr[-2000:])
        return json.loads(done.stdout.strip().splitlines()[-1])

    def region_nodes(self, scenario, fleet, endpoint, regions, *extra):
        for r in range(regions):
            self.start("amod-coverage", "--scenario", str(scenario), "--region", str(r),
                       "--fleet", fleet, "--connect", endpoint, *extra)

    def test_an_hour_in_lockstep_every_tick_answered_nothing_refused(self):
        scenario = REPO / "scenarios" / "builtin.toml"
        city_dir = self.export(scenario, "builtin")
        city = City(city_dir)
        self.assertEqual(city.region_count, 5)
        endpoint = free_endpoint()
        self.region_nodes(scenario, "py-hour", endpoint, 5)
        summary = self.fleet(city_dir, endpoint, "py-hour", "--hours", "1")
        print(f"\n  example fleet, 1 h, 5 region nodes: {json.dumps(summary)}", file=sys.stderr)
        self.assertEqual(summary["ticks_answered"], summary["ticks"])
        self.assertGreater(summary["targets_applied"], 0)
        self.assertEqual(summary["rejected_by_nodes"], 0)
        self.assertEqual(summary["refused_here"], 0)
        # A refusal is seen: the same with one untagged snapshot.
        summary = self.fleet(city_dir, endpoint, "py-hour", "--hours", "0.1", "--untagged-at", "3")
        self.assertEqual(summary["rejected_by_nodes"], 1, summary)

    def test_without_a_clock_the_nodes_own_clocks_agree_with_the_fleet(self):
        scenario = REPO / "scenarios" / "builtin.toml"
        city_dir = self.export(scenario, "builtin")
        endpoint = free_endpoint()
        self.region_nodes(scenario, "py-live", endpoint, 5, "--own-clock", "--clock-speed", "200",
                          "--clock-seed", "1")
        summary = self.fleet(city_dir, endpoint, "py-live", "--hours", "0.25", "--no-clock",
                             "--speed", "200")
        print(f"\n  example fleet without a clock, 200x: {json.dumps(summary)}", file=sys.stderr)
        # Live on a shared machine a batch may come late; most are in time.
        self.assertGreaterEqual(summary["ticks_answered"], summary["ticks"] // 2, summary)
        self.assertGreater(summary["targets_applied"], 0, summary)
        self.assertEqual(summary["rejected_by_nodes"], 0, summary)

    def test_a_recorded_python_fleet_drives_deepc_to_solved_plans(self):
        scenario = self.dir / "two.toml"
        two_region_scenario(scenario)
        city_dir = self.export(scenario, "two")
        record = self.dir / "recorded.json"
        endpoint = free_endpoint()
        self.region_nodes(scenario, "py-record", endpoint, 2, "--expect-plan")
        self.start("amod-deepc", "--scenario", str(scenario), "--random", "--record", str(record),
                   "--record-steps", "40", "--fleet", "py-record", "--connect", endpoint)
        hours = 41 * 600 / 3600 + 0.01
        summary = self.fleet(city_dir, endpoint, "py-record", "--hours", f"{hours:.3f}", "--expect-deepc")
        self.assertEqual(summary["ticks_answered"], summary["ticks"], summary)
        recorded = json.loads(record.read_text())
        self.assertEqual(len(recorded["steps"]), 40)
        for p in self.procs:
            p.kill()
            p.wait()
        self.procs.clear()
        endpoint = free_endpoint()
        self.region_nodes(scenario, "py-plan", endpoint, 2, "--expect-plan")
        self.start("amod-deepc", "--scenario", str(scenario), "--data", str(record), "--history-forecast",
                   "--fleet", "py-plan", "--connect", endpoint)
        summary = self.fleet(city_dir, endpoint, "py-plan", "--hours", "1", "--expect-deepc")
        print(f"\n  DeePC from the recorded Python fleet: {json.dumps(summary)}", file=sys.stderr)
        self.assertEqual(summary["ticks_answered"], summary["ticks"], summary)
        self.assertGreater(summary["plans"].get("SOLVED", 0) + summary["plans"].get("ALMOST_SOLVED", 0), 0,
                           summary)


if __name__ == "__main__":
    unittest.main()
