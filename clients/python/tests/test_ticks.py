"""The tick rule as the Python packages read it (``amod_client.ticks``),
against the golden file that ``cargo test`` checks Rust's rule with
(``tests/golden/ticks.json``, ``tests/tests/golden.rs``): both must agree
exactly."""

import json
import pathlib
import unittest

from amod_client.ticks import Timeline

GOLDEN = pathlib.Path(__file__).resolve().parents[3] / "tests" / "golden" / "ticks.json"


def timeline_of(case: dict) -> Timeline:
    kind = case["timeline"]
    if kind == "run":
        # Built from timing.json's excerpt, as the bridge and the example do.
        return Timeline.of_run(case["timing"])
    if kind == "wall":
        return Timeline.wall(case["ticks_per_upper"])
    if kind == "starting_at":
        return Timeline.starting_at(case["ticks_per_upper"], case["first_seq"])
    raise ValueError(f"unknown timeline {kind!r}")


class GoldenTicks(unittest.TestCase):
    def test_every_golden_tick(self):
        cases = json.loads(GOLDEN.read_text())["cases"]
        self.assertGreaterEqual(len(cases), 5)
        for case in cases:
            timeline = timeline_of(case)
            for seq, ends, at, warmup in case["ticks"]:
                with self.subTest(case=case["name"], seq=seq):
                    got = (timeline.upper_step_ended(seq), timeline.upper_step_at(seq),
                           timeline.is_warmup(seq))
                    self.assertEqual(got, (ends, at, warmup))

    def test_a_clockless_run_starts_at_the_golden_boundary(self):
        for per, now, first in json.loads(GOLDEN.read_text())["boundaries"]["cases"]:
            with self.subTest(per=per, now=now):
                self.assertEqual(Timeline.wall(per).next_boundary_after(now), first)

    def test_no_upper_step_is_one_tick_short(self):
        with self.assertRaises(ValueError):
            Timeline(ticks_per_upper=0)


if __name__ == "__main__":
    unittest.main()
