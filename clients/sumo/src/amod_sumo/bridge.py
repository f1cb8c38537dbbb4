"""The bridge: SUMO's vehicles as an amod fleet (docs/sumo.md).

Each SUMO step (1 s) the bridge settles the vehicles that arrived (pickup,
drop-off, a target reached), issues the requests of the replayed stream
that came due and matches the pool by amod's rule. Every T_l it publishes
the tick: each region's snapshot (from SUMO's positions), the request
events since the last tick and the tick itself; in lockstep it then waits
for every region's target batch and applies the targets as SUMO routes
before SUMO steps on. Without control (``none``) it publishes the same and
waits for nothing, so that the two runs differ only by the control.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from amod.v1 import common_pb2, control_pb2, fleet_pb2
from amod_client.city import City
from amod_client.fleet import FleetBus
from amod_client.ticks import Timeline
from amod_sumo.matching import Available, Pool, Reach, Request
from amod_sumo.replay import oracle_counts
from amod_sumo.sumo_fleet import SumoFleet

IDLE = common_pb2.VEHICLE_STATUS_IDLE
RELOCATING = common_pb2.VEHICLE_STATUS_RELOCATING
TO_PICKUP = common_pb2.VEHICLE_STATUS_TO_PICKUP
OCCUPIED = common_pb2.VEHICLE_STATUS_OCCUPIED
EVENT = fleet_pb2.RequestEventKind
REASON = common_pb2

# A target in this state counts as a target the nodes gave (a move).
MOVES = (REASON.TARGET_REASON_RELOCATE, REASON.TARGET_REASON_COVERAGE, REASON.TARGET_REASON_LP)


@dataclasses.dataclass
class Vehicle:
    """One vehicle of the fleet, as the bridge keeps it."""

    id: int
    # The wire's status. A coverage move is IDLE (staying in the region), as
    # amod's own fleet reports it; a transfer or LP move is RELOCATING.
    status: int = IDLE
    reason: int = 0  # the target's reason while it follows one (0: none)
    destination: int = 0  # the node it drives to, 0 when none
    request: Request | None = None
    newly_empty: bool = False
    leg_start_s: float = 0.0
    leg_city_s: float = 0.0

    def available(self) -> bool:
        return self.status in (IDLE, RELOCATING)


@dataclasses.dataclass
class Counts:
    """What happened in a run (the JSON summary's figures)."""

    issued: int = 0
    answered: int = 0
    cancelled: int = 0
    picked_up: int = 0
    wait_s: float = 0.0
    late_pickups: int = 0  # picked up after T_w (SUMO slower than the city's times)
    delivered: int = 0
    # Targets: received = refused + skipped + applied; applied = stays +
    # at_target + kept + moves; a move ends reached, interrupted (matched on
    # its way), superseded (another target first) or still on its way.
    targets_received: int = 0
    targets_refused: int = 0  # unknown vehicle or node
    targets_skipped: int = 0  # the vehicle was no longer empty
    targets_applied: int = 0
    targets_stays: int = 0  # TARGET_REASON_STAY
    targets_at_target: int = 0  # it stood at the target node already
    targets_kept: int = 0  # the target it follows again: nothing to change in SUMO
    targets_moves: int = 0  # a new route in SUMO
    targets_reached: int = 0
    targets_interrupted: int = 0
    targets_superseded: int = 0
    legs: int = 0
    legs_sumo_s: float = 0.0
    legs_city_s: float = 0.0
    command_errors: int = 0


class Bridge:
    """One run of SUMO as the fleet of deployment ``bus`` (``None``: no bus)."""

    def __init__(self, city: City, sumo: SumoFleet, requests: list[Request], fleet: list[int],
                 bus: FleetBus | None, *, window: tuple[float, float], warmup_ticks: int = 0):
        self.city, self.sumo, self.bus = city, sumo, bus
        self.requests, self.next_request = requests, 0
        self.issue_times = [r.issue_s for r in requests]
        timing = city.timing
        self.tick_s, self.window = timing["t_l_s"], window
        self.upper_s, self.horizon = timing["t_u_s"], timing["n"]
        self.warmup_ticks = warmup_ticks
        self.timeline = Timeline.of_run(timing)
        self.max_wait_s = timing["t_w_s"]
        self.pool = Pool(Reach(city, timing["t_w_s"]), timing["t_m_s"], timing["t_w_s"], sumo.step_s)
        self.vehicles = [Vehicle(i + 1) for i in range(len(fleet))]
        self.counts = Counts()
        self.events: list[fleet_pb2.RequestEvent] = []
        self.unsettled: set[int] = set()  # window requests not yet picked up or cancelled
        self.retries: dict[int, int] = {}  # vehicle -> the node a refused command sent it to
        self.start_s = 0.0
        # Wall time by job, seconds: SUMO's steps (with TraCI), the bridge's
        # own work per step (arrivals, requests, matching, routes), reading
        # the driving vehicles at a tick, publishing, waiting for the
        # nodes' targets, applying them.
        self.timing = dict.fromkeys(("sumo_s", "bridge_s", "positions_s", "publish_s", "wait_s", "apply_s"), 0.0)
        self.steps = 0
        for vehicle, node in zip(self.vehicles, fleet):
            sumo.place(vehicle.id, node)

    # -- time -------------------------------------------------------------

    def in_window(self, request: Request) -> bool:
        """Whether ``request`` counts in the metrics (issued in the window)."""
        return self.window[0] <= request.issue_s < self.window[1]

    def now_s(self) -> float:
        """The run's time: SUMO's, from the moment every vehicle stood."""
        return self.sumo.time_s() - self.start_s

    def settle_fleet(self, max_steps: int = 600) -> None:
        """Steps SUMO until every vehicle is parked where it starts; the run's
        time 0 is then."""
        for _ in range(max_steps):
            self.sumo.step()
            if all(self.sumo.parked.values()):
                self.start_s = self.sumo.time_s()
                return
        missing = sum(not p for p in self.sumo.parked.values())
        raise RuntimeError(f"{missing} vehicles not parked after {max_steps} SUMO steps")

    # -- one SUMO step ----------------------------------------------------

    def step(self) -> None:
        started = time.perf_counter()
        arrived = self.sumo.step()
        stepped = time.perf_counter()
        self.timing["sumo_s"] += stepped - started
        self.steps += 1
        now = self.now_s()
        for vehicle_id in arrived:
            self.arrive(self.vehicles[vehicle_id - 1], now)
        for vehicle_id, node in list(self.retries.items()):
            v = self.vehicles[vehicle_id - 1]
            if v.destination == node:
                self.send(v, node, now)
            else:
                del self.retries[vehicle_id]
        while self.next_request < len(self.requests) and self.requests[self.next_request].issue_s < now:
            request = self.requests[self.next_request]
            self.next_request += 1
            self.pool.add(request)
            self.event(EVENT.REQUEST_EVENT_KIND_ISSUED, request)
            if self.in_window(request):
                self.counts.issued += 1
                self.unsettled.add(request.id)
        if self.pool.waiting:
            self.match(now)
        self.timing["bridge_s"] += time.perf_counter() - stepped

    def match(self, now: float) -> None:
        available = []
        for v in self.vehicles:
            if v.available():
                p = self.sumo.position(v.id)
                available.append(Available(v.id - 1, p.next_node, p.remaining_s))
        outcome = self.pool.match(now, available)
        for request, index, _ in outcome.matched:
            v = self.vehicles[index]
            if v.reason in MOVES and v.destination:
                self.counts.targets_interrupted += 1
            v.status, v.reason, v.request = TO_PICKUP, 0, request
            self.event(EVENT.REQUEST_EVENT_KIND_MATCHED, request, v.id)
            if self.in_window(request):
                self.counts.answered += 1
            self.send(v, request.origin, now)
        for request in outcome.cancelled:
            self.event(EVENT.REQUEST_EVENT_KIND_CANCELLED, request)
            if self.in_window(request):
                self.counts.cancelled += 1
                self.unsettled.discard(request.id)

    def send(self, v: Vehicle, node: int, now: float) -> None:
        """Drives ``v`` to ``node``; one standing there arrives at once. A
        command SUMO refuses is counted and tried again every step."""
        v.destination = node
        self.retries.pop(v.id, None)
        try:
            trip_s = self.sumo.drive_to(v.id, node, follow=v.available())
        except (*self.sumo.errors, RuntimeError, ValueError):
            self.counts.command_errors += 1
            self.retries[v.id] = node
            return
        v.leg_start_s, v.leg_city_s = now, trip_s
        if self.sumo.parked[v.id] and self.sumo.position(v.id).node == node:
            self.arrive(v, now)

    def arrive(self, v: Vehicle, now: float) -> None:
        """``v`` parked: a pickup, a drop-off, a target reached, or a stop on
        the way (then on to its destination)."""
        node = self.sumo.position(v.id).node
        if v.destination and node != v.destination:
            self.send(v, v.destination, now)
            return
        if v.destination and v.leg_city_s > 0:
            self.counts.legs += 1
            self.counts.legs_sumo_s += now - v.leg_start_s
            self.counts.legs_city_s += v.leg_city_s
        if v.status == TO_PICKUP and v.request is not None:
            request = v.request
            self.event(EVENT.REQUEST_EVENT_KIND_PICKED_UP, request, v.id)
            if self.in_window(request):
                self.counts.picked_up += 1
                self.counts.wait_s += now - request.issue_s
                self.counts.late_pickups += now - request.issue_s > self.max_wait_s + 1e-9
                self.unsettled.discard(request.id)
            v.status = OCCUPIED
            self.send(v, request.destination, now)
        elif v.status == OCCUPIED:
            v.status, v.request, v.destination, v.newly_empty = IDLE, None, 0, True
            self.counts.delivered += 1
        else:
            if v.reason in MOVES and v.destination:
                self.counts.targets_reached += 1
            v.status, v.reason, v.destination = IDLE, 0, 0

    def event(self, kind: int, request: Request, vehicle: int = 0) -> None:
        self.events.append(fleet_pb2.RequestEvent(
            request_id=request.id, kind=kind, origin=request.origin, destination=request.destination,
            issue_time_ms=round(request.issue_s * 1000), vehicle_id=vehicle))

    # -- the tick ---------------------------------------------------------

    def snapshots(self, seq: int, epoch: int) -> list[fleet_pb2.RegionVehicles]:
        self.sumo.refresh(v.id for v in self.vehicles)
        out = [fleet_pb2.RegionVehicles(tick_seq=seq, region=r, epoch=epoch, fleet_size=len(self.vehicles))
               for r in range(self.city.region_count)]
        for v in self.vehicles:
            p = self.sumo.position(v.id)
            out[self.city.region_of[p.next_node]].vehicles.append(fleet_pb2.VehicleState(
                id=v.id, node=p.node, next_node=p.next_node, eta_s=p.remaining_s,
                status=v.status, newly_empty=v.newly_empty, target_node=v.destination))
            v.newly_empty = False
        return out

    def forecast(self, first: int) -> control_pb2.DemandForecast:
        """The oracle forecast for upper steps ``first..first + N`` from the
        replayed stream, as amod's fleet publishes it at every tick that
        ends an upper step."""
        r = self.city.region_count
        origins, destinations = oracle_counts(self.requests, self.issue_times, self.city.region_of, r,
                                              first, self.horizon, self.upper_s)
        return control_pb2.DemandForecast(step=first, regions=r, horizon=self.horizon,
                                          requests_from=origins, requests_to=destinations,
                                          epoch=self.bus.epoch)

    def apply(self, target, now: float) -> None:
        """One target of a region's batch."""
        self.counts.targets_received += 1
        if not 1 <= target.vehicle_id <= len(self.vehicles) or target.node not in self.city.region_of:
            self.counts.targets_refused += 1
            return
        v = self.vehicles[target.vehicle_id - 1]
        if not v.available():
            self.counts.targets_skipped += 1
            return
        self.counts.targets_applied += 1
        if target.reason == v.reason and target.node == v.destination:
            self.counts.targets_kept += 1
            return
        if v.reason in MOVES and v.destination:
            self.counts.targets_superseded += 1
        p = self.sumo.position(v.id)
        if target.reason == REASON.TARGET_REASON_STAY:
            # Stop at the end of the edge it is on (amod's rule).
            self.counts.targets_stays += 1
            v.status, v.reason = IDLE, 0
            if not self.sumo.parked[v.id]:
                self.send(v, p.next_node, now)
            v.destination = 0
            return
        if self.sumo.parked[v.id] and p.node == target.node:
            self.counts.targets_at_target += 1
            v.status, v.reason, v.destination = IDLE, 0, 0
            return
        self.counts.targets_moves += 1
        v.reason = target.reason
        v.status = IDLE if target.reason == REASON.TARGET_REASON_COVERAGE else RELOCATING
        self.send(v, target.node, now)

    def run(self, ticks: int, *, settle_ticks: int, control: bool, seed: int, regions: list[int],
            answer_timeout_s: float) -> dict:
        """Runs ``ticks`` ticks, then up to ``settle_ticks`` more until every
        request of the window is picked up or cancelled; returns the summary."""
        answered = waited = 0
        n = 0
        started = time.monotonic()
        while True:
            n += 1
            if n > 1:
                for _ in range(round(self.tick_s / self.sumo.step_s)):
                    self.step()
            last = n >= ticks + settle_ticks or (n >= ticks and not self.unsettled)
            if n % 120 == 0:  # every simulated hour, on stderr
                print(f"amod-sumo: tick {n} ({self.now_s() / 3600:.1f} h): {self.counts.answered} of "
                      f"{self.counts.issued} window requests answered, {time.monotonic() - started:.0f} s",
                      file=sys.stderr, flush=True)
            if self.bus is not None:
                # In lockstep with the nodes: always under control, and
                # during a warm-up (the data-collection policy) in any case.
                lockstep = control or n <= self.warmup_ticks
                waited += lockstep
                answered += self.tick(n, seed, lockstep, last, regions, answer_timeout_s)
            if last:
                break
        return self.summary(n, waited, answered, time.monotonic() - started)

    def tick(self, seq: int, seed: int, lockstep: bool, last: bool, regions: list[int],
             timeout_s: float) -> bool:
        now = self.now_s()
        step = self.timeline.upper_step_ended(seq)
        began = time.perf_counter()
        snapshots = self.snapshots(seq, self.bus.epoch)
        positioned = time.perf_counter()
        self.timing["positions_s"] += positioned - began
        tick = self.bus.tick(seq, now, step, seed=seed, lockstep=True, last=last,
                             warmup=seq <= self.warmup_ticks)
        events = fleet_pb2.RequestEvents(tick_seq=seq, epoch=self.bus.epoch, events=self.events)
        self.events = []
        forecast = self.forecast(step + 1) if step else None
        self.bus.publish(tick, snapshots, events, forecast=forecast)
        published = time.perf_counter()
        self.timing["publish_s"] += published - positioned
        if not lockstep:
            return False
        batches = self.bus.targets(seq, regions, timeout_s)
        waited = time.perf_counter()
        self.timing["wait_s"] += waited - published
        for region in sorted(batches):
            for target in batches[region].targets:
                self.apply(target, now)
        self.timing["apply_s"] += time.perf_counter() - waited
        return len(batches) == len(regions)

    def summary(self, ticks: int, waited: int, answered: int, wall_s: float) -> dict:
        c = self.counts
        return {
            "ticks": ticks,
            "ticks_waited": waited,
            "ticks_answered": answered,
            "issued": c.issued,
            "answered": c.answered,
            "cancelled": c.cancelled,
            "answer_rate": c.answered / c.issued if c.issued else None,
            "mean_wait_s": c.wait_s / c.picked_up if c.picked_up else None,
            "picked_up": c.picked_up,
            "late_pickups": c.late_pickups,
            "unsettled": len(self.unsettled),
            "delivered": c.delivered,
            "targets": {name.removeprefix("targets_"): value
                        for name, value in dataclasses.asdict(c).items() if name.startswith("targets_")},
            "sumo_over_city_time": c.legs_sumo_s / c.legs_city_s if c.legs_city_s else None,
            "legs": c.legs,
            "sumo": {"steps": self.steps, "teleports": self.sumo.teleports,
                     "reinserted": self.sumo.reinserted, "stop_fallbacks": self.sumo.stop_fallbacks,
                     "command_errors": c.command_errors},
            "wall_s": round(wall_s, 3),
            "time_s": {k: round(v, 3) for k, v in self.timing.items()},
            "ms_per_sumo_step": round(1000 * self.timing["sumo_s"] / self.steps, 4) if self.steps else None,
            # The control's share of the wall time: waiting for the nodes'
            # targets and applying them.
            "control_share": round((self.timing["wait_s"] + self.timing["apply_s"]) / wall_s, 4),
            "sim_s_per_wall_s": round(self.now_s() / wall_s, 2),
        }
