"""Fastest paths on the city for the bridge's routes: A* on the city's
travel times, exact (the same times as ``City.fastest_path``'s Dijkstra),
a few times faster in Python because it looks toward the target.

The heuristic is the straight-line distance to the target times the
smallest time per metre of straight line over all edges: no path can beat
it (each edge takes at least that ratio times its own straight line, and
straight lines obey the triangle inequality), so it is consistent and the
first time the target is taken off the queue its time is the fastest.
"""

from __future__ import annotations

import heapq
import math

from amod_client.city import City

EARTH_M = 6_371_000.0


class FastestPaths:
    """Fastest paths by ``travel_time`` between city nodes."""

    def __init__(self, city: City):
        self.out_edges = city.out_edges
        lat0 = math.radians(sum(lat for _, lat in city.position.values()) / len(city.position))
        self._xy = {n: (math.radians(lon) * math.cos(lat0) * EARTH_M, math.radians(lat) * EARTH_M)
                    for n, (lon, lat) in city.position.items()}
        ratio = math.inf
        for source, edges in city.out_edges.items():
            for target, time_s in edges:
                straight = self._distance(source, target)
                if straight > 1e-6:
                    ratio = min(ratio, time_s / straight)
        # Slightly under the bound, so that rounding never overestimates.
        self._s_per_m = 0.0 if math.isinf(ratio) else ratio * (1 - 1e-9)

    def _distance(self, a: int, b: int) -> float:
        (xa, ya), (xb, yb) = self._xy[a], self._xy[b]
        return math.hypot(xa - xb, ya - yb)

    def path(self, source: int, target: int) -> list[int]:
        """The nodes of a fastest path, both ends included (``[source]``
        when they are one); ``ValueError`` when there is none."""
        if source == target:
            return [source]
        best = {source: 0.0}
        before: dict[int, int] = {}
        done: set[int] = set()
        queue = [(self._s_per_m * self._distance(source, target), source)]
        while queue:
            _, node = heapq.heappop(queue)
            if node == target:
                break
            if node in done:
                continue
            done.add(node)
            base = best[node]
            for to, edge_s in self.out_edges[node]:
                t = base + edge_s
                if t < best.get(to, math.inf):
                    best[to] = t
                    before[to] = node
                    heapq.heappush(queue, (t + self._s_per_m * self._distance(to, target), to))
        else:
            raise ValueError(f"no path from {source} to {target}")
        path = [target]
        while path[-1] != source:
            path.append(before[path[-1]])
        return path[::-1]
