"""Matching by amod's rule (docs/simulator.md, "Matching"; ``amod_sim_core``):
pure, no SUMO and no clock, so it is tested alone (tests/test_matching.py),
and against the golden pools that ``cargo test`` checks the simulator with
(``tests/golden/matching.json``).

A request waits in the pool for at most T_m. At every step it is matched,
in issue order, to the available vehicle (idle or relocating) that reaches
its origin fastest, by the city's travel times, if that vehicle gets there
within T_w of the request's issue; ties go to the lowest vehicle index. A
request still unmatched when its next chance would come after T_m is
cancelled. A vehicle's time to an origin is its time to the next node on
its way plus the fastest time from there.
"""

from __future__ import annotations

import dataclasses
import heapq
import struct

from amod_client.city import City


def f32(seconds: float) -> float:
    """``seconds`` rounded to the nearest f32, as the simulator's all-pairs
    travel times are kept (``amod_city::paths``)."""
    return struct.unpack("f", struct.pack("f", seconds))[0]


class Reach:
    """For each origin, the nodes that reach it within ``max_s``, fastest
    first (a bounded Dijkstra on the reversed city, computed on first use
    and kept: the city is fixed)."""

    def __init__(self, city: City, max_s: float):
        self.max_s = max_s
        self._into: dict[int, list[tuple[int, float]]] = {node: [] for node in city.nodes}
        for source in city.nodes:
            for target, time_s in city.out_edges[source]:
                self._into[target].append((source, time_s))
        self._cache: dict[int, list[tuple[int, float]]] = {}

    def of(self, origin: int) -> list[tuple[int, float]]:
        """``[(node, seconds to origin), …]`` within ``max_s``, by time and
        then node id."""
        found = self._cache.get(origin)
        if found is not None:
            return found
        best = {origin: 0.0}
        queue = [(0.0, origin)]
        while queue:
            time_s, node = heapq.heappop(queue)
            if time_s > best[node]:
                continue
            for before, edge_s in self._into[node]:
                t = time_s + edge_s
                # A little past max_s in f64 may be within it in f32.
                if t <= self.max_s * (1 + 1e-6) and t < best.get(before, float("inf")):
                    best[before] = t
                    heapq.heappush(queue, (t, before))
        # As the simulator stores them: f32 (times equal in f32 are ties
        # there, broken by vehicle index; compared in f64 they were not).
        found = sorted(((node, f32(t)) for node, t in best.items() if f32(t) <= self.max_s),
                       key=lambda item: (item[1], item[0]))
        self._cache[origin] = found
        return found


@dataclasses.dataclass(frozen=True)
class Request:
    """One passenger request of the replayed stream."""

    id: int
    issue_s: float
    origin: int
    destination: int


@dataclasses.dataclass(frozen=True)
class Available:
    """An available vehicle as matching sees it: its index, the node it is at
    or heading to, and the seconds until it gets there."""

    index: int
    next_node: int
    remaining_s: float


@dataclasses.dataclass
class Outcome:
    """What one round of matching decided."""

    matched: list[tuple[Request, int, float]]  # request, vehicle index, ETA from now (s)
    cancelled: list[Request]


class Pool:
    """The matching pool: requests waiting, in issue order."""

    def __init__(self, reach: Reach, pool_s: float, max_wait_s: float, step_s: float):
        if reach.max_s < max_wait_s:
            raise ValueError("the reach must cover T_w")
        self.reach, self.pool_s, self.max_wait_s, self.step_s = reach, pool_s, max_wait_s, step_s
        self.waiting: list[Request] = []

    def add(self, request: Request) -> None:
        """A request issued (they come in issue order)."""
        self.waiting.append(request)

    def match(self, now_s: float, available: list[Available]) -> Outcome:
        """Matches the pool at ``now_s`` against ``available`` (each vehicle
        at most once)."""
        outcome = Outcome(matched=[], cancelled=[])
        if not self.waiting:
            return outcome
        by_node: dict[int, list[Available]] = {}
        for vehicle in available:
            by_node.setdefault(vehicle.next_node, []).append(vehicle)
        taken: set[int] = set()
        still = []
        for request in self.waiting:
            budget = request.issue_s + self.max_wait_s - now_s
            found = self._nearest(request.origin, budget, by_node, taken) if budget >= 0 else None
            if found is not None:
                vehicle, eta = found
                taken.add(vehicle)
                outcome.matched.append((request, vehicle, eta))
            elif now_s + self.step_s > request.issue_s + self.pool_s + 1e-9:
                outcome.cancelled.append(request)
            else:
                still.append(request)
        self.waiting = still
        return outcome

    def _nearest(self, origin, budget, by_node, taken) -> tuple[int, float] | None:
        best: tuple[float, int] | None = None
        for node, time_s in self.reach.of(origin):
            if time_s > budget or (best is not None and time_s > best[0]):
                break
            for vehicle in by_node.get(node, ()):
                if vehicle.index in taken:
                    continue
                eta = vehicle.remaining_s + time_s
                if eta <= budget and (best is None or (eta, vehicle.index) < best):
                    best = (eta, vehicle.index)
        return None if best is None else (best[1], best[0])
