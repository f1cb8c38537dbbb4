"""The replayed stream's oracle forecast: the true counts of each upper
step by origin and destination region, as amod's fleet publishes them."""

import unittest

from amod_sumo.matching import Request
from amod_sumo.replay import oracle_counts

REGION_OF = {10: 0, 11: 0, 20: 1}
REQUESTS = [
    Request(1, 5.0, 10, 20),     # step 1: 0 -> 1
    Request(2, 599.9, 20, 11),   # step 1: 1 -> 0
    Request(3, 600.0, 11, 10),   # step 2: 0 -> 0
    Request(4, 1250.0, 20, 20),  # step 3: 1 -> 1
    Request(5, 1900.0, 10, 20),  # step 4: beyond a horizon of 2 from step 2
]
TIMES = [r.issue_s for r in REQUESTS]


class OracleCountsTest(unittest.TestCase):
    def test_counts_by_step_and_region(self):
        origins, destinations = oracle_counts(REQUESTS, TIMES, REGION_OF, 2, first=1, horizon=3,
                                              upper_s=600.0)
        self.assertEqual(origins, [1, 1, 1, 0, 0, 1])
        self.assertEqual(destinations, [1, 1, 1, 0, 0, 1])

    def test_from_a_later_step_within_the_horizon_only(self):
        origins, destinations = oracle_counts(REQUESTS, TIMES, REGION_OF, 2, first=2, horizon=2,
                                              upper_s=600.0)
        self.assertEqual(origins, [1, 0, 0, 1])
        self.assertEqual(destinations, [1, 0, 0, 1])
        # Both count the same requests.
        self.assertEqual(sum(origins), sum(destinations))


if __name__ == "__main__":
    unittest.main()


class GoldenForecast(unittest.TestCase):
    """The oracle forecast as the bridge counts it, against the golden one
    ``cargo test`` checks the fleet's with (``tests/golden/forecast.json``)."""

    def test_the_golden_forecast(self):
        import json
        import pathlib

        path = pathlib.Path(__file__).resolve().parents[3] / "tests" / "golden" / "forecast.json"
        golden = json.loads(path.read_text())
        requests = [Request(rid, issue_s, origin, destination)
                    for rid, issue_s, origin, destination in golden["requests"]]
        regions = golden["regions"]
        # Requests name regions here: each region its own node.
        origins, destinations = oracle_counts(
            requests, [r.issue_s for r in requests], {r: r for r in range(regions)}, regions,
            golden["first"], golden["horizon"], golden["upper_s"])
        self.assertEqual(origins, golden["requests_from"])
        self.assertEqual(destinations, golden["requests_to"])
