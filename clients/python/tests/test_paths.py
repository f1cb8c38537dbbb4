"""Fastest paths as the Python packages compute them (``City.fastest_path``
here, the SUMO bridge's A* in clients/sumo), against the golden travel
times ``cargo test`` checks Rust's all-pairs paths with
(``tests/golden/paths.json``). The built-in city is exported by
``amod-sim`` from $AMOD_BIN (skipped, saying so, without it; a failure
under AMOD_REQUIRE_ALL)."""

import json
import os
import pathlib
import shutil
import struct
import subprocess
import tempfile
import unittest

from amod_client.city import City

REPO = pathlib.Path(__file__).resolve().parents[3]
GOLDEN = REPO / "tests" / "golden" / "paths.json"
BIN = os.environ.get("AMOD_BIN")
SIM = pathlib.Path(BIN or "") / "amod-sim"
MISSING = None if BIN and SIM.is_file() else f"no amod-sim in AMOD_BIN={BIN}"
if MISSING and os.environ.get("AMOD_REQUIRE_ALL"):
    raise RuntimeError(f"AMOD_REQUIRE_ALL is set, yet {MISSING}")


def f32(seconds: float) -> float:
    """As amod_city::paths keeps travel times."""
    return struct.unpack("f", struct.pack("f", seconds))[0]


def f32_steps(a: float, b: float) -> int:
    """How many f32 values apart ``a`` and ``b`` lie (both positive)."""
    bits = [struct.unpack("i", struct.pack("f", x))[0] for x in (a, b)]
    return abs(bits[0] - bits[1])


def exported_city(scenario: str) -> tuple[City, pathlib.Path]:
    out = pathlib.Path(tempfile.mkdtemp(prefix="amod-paths-"))
    subprocess.run([str(SIM), "network", "--scenario", str(REPO / scenario), "--export", str(out / "city")],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return City(out / "city"), out


def path_time(city: City, path: list[int]) -> float:
    return sum(city.edge_time(a, b) for a, b in zip(path, path[1:]))


@unittest.skipIf(MISSING, f"SKIPPED: {MISSING}")
class GoldenPaths(unittest.TestCase):
    def test_the_fastest_paths_take_the_golden_times(self):
        golden = json.loads(GOLDEN.read_text())
        city, scratch = exported_city(golden["scenario"])
        self.addCleanup(shutil.rmtree, scratch, True)
        self.assertGreaterEqual(len(golden["pairs"]), 10)
        for source, target, seconds, nodes in golden["pairs"]:
            with self.subTest(source=source, target=target):
                path = city.fastest_path(source, target)
                # Within one f32 step (tests/tests/golden.rs says why).
                self.assertLessEqual(f32_steps(path_time(city, path), seconds), 1)
                self.assertEqual(len(path), nodes)


if __name__ == "__main__":
    unittest.main()
