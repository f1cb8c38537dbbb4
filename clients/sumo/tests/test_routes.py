"""The bridge's A* against a plain Dijkstra: the same fastest times on
random cities, a path when source and target are one, an error when none."""

import heapq
import random
import types
import unittest

from amod_sumo.routes import FastestPaths


def random_city(seed: int, side: int = 9) -> types.SimpleNamespace:
    """A grid of side x side nodes about 100 m apart (jittered), most
    streets both ways, each edge's time its straight length over a random
    speed of 5 to 20 m/s, plus detours (an edge much slower than its line)."""
    rng = random.Random(seed)
    position, out = {}, {}
    for i in range(side):
        for j in range(side):
            node = i * side + j + 1
            position[node] = (114.0 + 0.001 * j + rng.uniform(-3e-4, 3e-4),
                              22.5 + 0.0009 * i + rng.uniform(-3e-4, 3e-4))
            out[node] = []
    paths = FastestPaths(types.SimpleNamespace(out_edges=out, position=position))
    for i in range(side):
        for j in range(side):
            a = i * side + j + 1
            for b in (a + 1 if j + 1 < side else None, a + side if i + 1 < side else None):
                if b is None:
                    continue
                for s, t in ((a, b), (b, a)):
                    if rng.random() < 0.85:
                        speed = rng.uniform(5.0, 20.0) / (3.0 if rng.random() < 0.1 else 1.0)
                        out[s].append((t, max(paths._distance(s, t) / speed, 0.01)))
    return types.SimpleNamespace(out_edges=out, position=position)


def dijkstra_time(city, source: int, target: int) -> float | None:
    best, queue = {source: 0.0}, [(0.0, source)]
    while queue:
        t, node = heapq.heappop(queue)
        if node == target:
            return t
        if t > best[node]:
            continue
        for to, edge_s in city.out_edges[node]:
            if t + edge_s < best.get(to, float("inf")):
                best[to] = t + edge_s
                heapq.heappush(queue, (t + edge_s, to))
    return None


class FastestPathsTest(unittest.TestCase):
    def test_the_same_fastest_times_as_dijkstra(self):
        for seed in range(5):
            city = random_city(seed)
            paths = FastestPaths(city)
            rng = random.Random(100 + seed)
            for _ in range(60):
                source, target = rng.sample(sorted(city.out_edges), 2)
                expected = dijkstra_time(city, source, target)
                if expected is None:
                    with self.assertRaises(ValueError):
                        paths.path(source, target)
                    continue
                path = paths.path(source, target)
                self.assertEqual((path[0], path[-1]), (source, target))
                edges = dict(((s, t), e) for s in city.out_edges for t, e in city.out_edges[s])
                self.assertAlmostEqual(sum(edges[e] for e in zip(path, path[1:])), expected, places=9)

    def test_a_node_to_itself_is_the_node(self):
        city = random_city(1)
        self.assertEqual(FastestPaths(city).path(5, 5), [5])


if __name__ == "__main__":
    unittest.main()


class GoldenPaths(unittest.TestCase):
    """The bridge's A* on the built-in city takes the golden times that
    ``cargo test`` checks Rust's all-pairs paths with
    (``tests/golden/paths.json``; the city exported by $AMOD_BIN's
    amod-sim, skipped without it, a failure under AMOD_REQUIRE_ALL)."""

    def test_the_routes_take_the_golden_times(self):
        import json
        import os
        import pathlib
        import shutil
        import struct
        import subprocess
        import tempfile

        from amod_client.city import City

        repo = pathlib.Path(__file__).resolve().parents[3]
        sim = pathlib.Path(os.environ.get("AMOD_BIN") or "/nonexistent") / "amod-sim"
        if not sim.is_file():
            if os.environ.get("AMOD_REQUIRE_ALL"):
                self.fail(f"AMOD_REQUIRE_ALL is set, yet there is no {sim}")
            self.skipTest(f"SKIPPED: no amod-sim in AMOD_BIN ({sim})")
        golden = json.loads((repo / "tests" / "golden" / "paths.json").read_text())
        scratch = pathlib.Path(tempfile.mkdtemp(prefix="amod-routes-"))
        self.addCleanup(shutil.rmtree, scratch, True)
        subprocess.run([str(sim), "network", "--scenario", str(repo / golden["scenario"]), "--export",
                        str(scratch / "city")], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        city = City(scratch / "city")
        paths = FastestPaths(city)
        for source, target, seconds, nodes in golden["pairs"]:
            with self.subTest(source=source, target=target):
                path = paths.path(source, target)
                total = sum(city.edge_time(a, b) for a, b in zip(path, path[1:]))
                # Within one f32 step (tests/tests/golden.rs says why).
                bits = [struct.unpack("i", struct.pack("f", x))[0] for x in (total, seconds)]
                self.assertLessEqual(abs(bits[0] - bits[1]), 1)
                self.assertEqual(len(path), nodes)
