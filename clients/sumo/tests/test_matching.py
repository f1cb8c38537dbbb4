"""amod's matching rule in the bridge, without SUMO: known answers on a
small line city, and the reach against brute force."""

import itertools
import json
import pathlib
import types
import unittest

from amod_sumo.matching import Available, Pool, Reach, Request


def line_city(times: list[float]) -> types.SimpleNamespace:
    """Nodes 1..n on a line, both ways, edge i -> i+1 taking times[i-1] s."""
    nodes = list(range(1, len(times) + 2))
    out = {n: [] for n in nodes}
    for i, t in enumerate(times, start=1):
        out[i].append((i + 1, t))
        out[i + 1].append((i, t))
    return types.SimpleNamespace(nodes=nodes, out_edges=out)


CITY = line_city([60.0, 60.0, 60.0, 60.0, 60.0])  # nodes 1..6, a minute apart


def pool() -> Pool:
    return Pool(Reach(CITY, 240.0), pool_s=60.0, max_wait_s=240.0, step_s=1.0)


class ReachTest(unittest.TestCase):
    def test_the_nodes_within_the_budget_fastest_first(self):
        self.assertEqual(Reach(CITY, 240.0).of(1), [(1, 0.0), (2, 60.0), (3, 120.0), (4, 180.0), (5, 240.0)])
        self.assertEqual(Reach(CITY, 90.0).of(3), [(3, 0.0), (2, 60.0), (4, 60.0)])

    def test_agrees_with_brute_force_on_an_uneven_city(self):
        times = [13.0, 250.0, 7.5, 31.0, 90.0, 44.0]
        city = line_city(times)
        reach = Reach(city, 240.0)
        for origin, node in itertools.product(city.nodes, city.nodes):
            lo, hi = sorted((origin, node))
            direct = sum(times[lo - 1:hi - 1])  # the only path on a line
            found = dict(reach.of(origin)).get(node)
            if direct <= 240.0:
                self.assertAlmostEqual(found, direct, msg=(origin, node))
            else:
                self.assertIsNone(found, (origin, node))


class PoolTest(unittest.TestCase):
    def test_the_vehicle_that_reaches_the_origin_first_wins(self):
        p = pool()
        p.add(Request(1, 0.0, origin=3, destination=6))
        # Vehicle 0 stands two minutes away; vehicle 1 is 10 s from node 2.
        outcome = p.match(1.0, [Available(0, 1, 0.0), Available(1, 2, 10.0)])
        self.assertEqual([(r.id, v, eta) for r, v, eta in outcome.matched], [(1, 1, 70.0)])
        self.assertEqual(p.waiting, [])

    def test_ties_go_to_the_lowest_index_and_a_vehicle_serves_one_request(self):
        p = pool()
        p.add(Request(1, 0.0, origin=3, destination=6))
        p.add(Request(2, 0.5, origin=3, destination=1))
        outcome = p.match(1.0, [Available(7, 4, 0.0), Available(2, 2, 0.0)])
        # Issue order: request 1 first, to the lower index of the tie.
        self.assertEqual([(r.id, v) for r, v, _ in outcome.matched], [(1, 2), (2, 7)])

    def test_beyond_t_w_of_the_issue_nobody_is_matched_and_t_m_cancels(self):
        p = pool()
        p.add(Request(1, 0.0, origin=6, destination=1))
        far = [Available(0, 1, 0.0)]  # five minutes away: beyond T_w
        self.assertEqual(p.match(1.0, far).matched, [])
        self.assertEqual(len(p.waiting), 1)
        # Still waiting just before T_m; the budget shrinks with the wait.
        near = [Available(0, 3, 0.0)]  # three minutes away
        self.assertEqual(p.match(59.0, far).cancelled, [])
        outcome = p.match(60.0, near)  # 60 + 180 = 240: just within T_w
        self.assertEqual([(r.id, eta) for r, _, eta in outcome.matched], [(1, 180.0)])

    def test_a_request_whose_next_chance_comes_after_t_m_is_cancelled(self):
        p = pool()
        p.add(Request(1, 0.0, origin=6, destination=1))
        self.assertEqual(p.match(59.0, []).cancelled, [])
        self.assertEqual([r.id for r in p.match(60.0, []).cancelled], [1])
        self.assertEqual(p.waiting, [])

    def test_the_reach_must_cover_t_w(self):
        with self.assertRaises(ValueError):
            Pool(Reach(CITY, 100.0), pool_s=60.0, max_wait_s=240.0, step_s=1.0)


if __name__ == "__main__":
    unittest.main()


GOLDEN = pathlib.Path(__file__).resolve().parents[3] / "tests" / "golden" / "matching.json"


def zero_based_line(times: list[float]) -> types.SimpleNamespace:
    """Nodes 0..n on a line, both ways, edge i joining i and i+1."""
    nodes = list(range(len(times) + 1))
    out = {n: [] for n in nodes}
    for i, t in enumerate(times):
        out[i].append((i + 1, t))
        out[i + 1].append((i, t))
    return types.SimpleNamespace(nodes=nodes, out_edges=out)


class GoldenPools(unittest.TestCase):
    """The golden pools that ``cargo test`` runs the simulator on
    (``tests/tests/golden.rs``): the same decisions, exactly."""

    def test_every_golden_pool(self):
        golden = json.loads(GOLDEN.read_text())
        self.assertGreaterEqual(len(golden["cases"]), 5)
        for case in golden["cases"]:
            with self.subTest(case=case["name"]):
                city = zero_based_line(case["edge_times_s"])
                p = Pool(Reach(city, golden["max_wait_s"]), golden["pool_s"], golden["max_wait_s"],
                         golden["step_s"])
                for rid, issue_s, origin, destination in case["requests"]:
                    p.add(Request(rid, issue_s, origin, destination))
                available = [Available(i, node, 0.0) for i, node in enumerate(case["vehicles"])]
                outcome = p.match(golden["now_s"], available)
                matched = sorted([r.id, v, eta] for r, v, eta in outcome.matched)
                self.assertEqual(matched, [list(m) for m in case["matched"]])
                self.assertEqual([r.id for r in p.waiting], case["waiting"])
