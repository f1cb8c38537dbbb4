#!/usr/bin/env python3
"""A small example fleet: vehicles and passenger requests on an exported city,
controlled by the amod nodes over Zenoh, in lockstep.

Start the city's nodes first (they connect to this fleet's endpoint), e.g.
for the built-in city with coverage control:

    amod-sim network --scenario scenarios/builtin.toml --export /tmp/city
    for r in 0 1 2 3 4; do amod-coverage --scenario scenarios/builtin.toml \\
        --region $r --fleet py --connect tcp/127.0.0.1:7447 & done
    python examples/fleet.py --city /tmp/city --fleet py --listen tcp/127.0.0.1:7447

Requests arrive at random (Poisson, origins and destinations uniform over
the nodes); each is matched to the nearest empty vehicle (straight-line)
within --reach-km, or cancelled after T_m unmatched. Each tick (T_l)
vehicles drive T_l seconds along fastest paths; the fleet then publishes
every region's snapshot, the tick's request events and the tick, waits for
every region's batch and applies the targets. Prints a JSON summary on
stdout; in lockstep, exits 1 if a tick went unanswered. With --no-clock it
is live: no tick on the wire, the ticks numbered by the wall clock as the
nodes' own clocks number them (start them with --own-clock --clock-speed X
--clock-seed SEED), and the batches that came taken at each tick.
"""

import argparse
import json
import math
import random
import sys
import time

import zenoh

from amod.v1 import common_pb2, fleet_pb2
from amod_client.city import City
from amod_client.fleet import FleetBus, WallClock, session_config
from amod_client.ticks import Timeline

IDLE = common_pb2.VEHICLE_STATUS_IDLE
RELOCATING = common_pb2.VEHICLE_STATUS_RELOCATING
TO_PICKUP = common_pb2.VEHICLE_STATUS_TO_PICKUP
OCCUPIED = common_pb2.VEHICLE_STATUS_OCCUPIED
EVENT = fleet_pb2.RequestEventKind


class Vehicle:
    def __init__(self, ident: int, node: int):
        self.id = ident
        self.node = node  # the node it stands at, or last passed
        self.path: list[int] = []  # the nodes still ahead, the next first
        self.on_edge_s = 0.0  # seconds driven on the edge to path[0]
        self.target = 0
        self.status = IDLE
        self.request = None  # (id, origin, destination) when matched
        self.newly_empty = False

    def empty(self) -> bool:
        return self.status in (IDLE, RELOCATING)

    def next_node(self) -> int:
        return self.path[0] if self.path else self.node

    def drive(self, city: City, seconds: float) -> None:
        while seconds > 0 and self.path:
            edge_s = city.edge_time(self.node, self.path[0])
            if self.on_edge_s + seconds < edge_s:
                self.on_edge_s += seconds
                return
            seconds -= edge_s - self.on_edge_s
            self.node, self.on_edge_s = self.path.pop(0), 0.0

    def head_for(self, city: City, target: int) -> None:
        start = self.next_node()
        ahead = city.fastest_path(start, target)
        self.path = ([start] if self.path else []) + ahead[1:]
        self.target = target

    def state(self, city: City) -> fleet_pb2.VehicleState:
        eta = city.edge_time(self.node, self.path[0]) - self.on_edge_s if self.path else 0.0
        return fleet_pb2.VehicleState(
            id=self.id, node=self.node, next_node=self.next_node(), eta_s=max(eta, 0.0),
            status=self.status, newly_empty=self.newly_empty,
            target_node=self.target if self.path else 0,
        )


def km(city: City, a: int, b: int) -> float:
    (x1, y1), (x2, y2) = city.position[a], city.position[b]
    dx = (x2 - x1) * 111.32 * math.cos(math.radians((y1 + y2) / 2))
    return math.hypot(dx, (y2 - y1) * 110.57)


class Fleet:
    """The example's simulator: vehicles, requests, matching, events."""

    def __init__(self, city: City, vehicles: int, per_hour: float, reach_km: float, seed: int):
        self.city, self.per_hour, self.reach_km = city, per_hour, reach_km
        self.rng = random.Random(seed)
        self.vehicles = [Vehicle(i + 1, self.rng.choice(city.nodes)) for i in range(vehicles)]
        self.pending: dict[int, tuple[int, int, float]] = {}  # id -> origin, destination, issued at
        self.next_request = 1
        self.events: list[fleet_pb2.RequestEvent] = []
        self.stats = {"issued": 0, "matched": 0, "cancelled": 0, "delivered": 0}

    def event(self, kind, ident, origin, destination, issued_s, vehicle=0):
        self.events.append(fleet_pb2.RequestEvent(
            request_id=ident, kind=kind, origin=origin, destination=destination,
            issue_time_ms=round(issued_s * 1000), vehicle_id=vehicle))

    def advance(self, now_s: float, tick_s: float, max_pool_s: float) -> None:
        """Drives tick_s seconds, then settles arrivals, issues and matches."""
        for v in self.vehicles:
            v.newly_empty = False
            v.drive(self.city, tick_s)
            if v.path:
                continue
            if v.status == TO_PICKUP:
                ident, origin, destination = v.request
                self.event(EVENT.REQUEST_EVENT_KIND_PICKED_UP, ident, origin, destination, now_s, v.id)
                v.status = OCCUPIED
                v.head_for(self.city, destination)
            elif v.status == OCCUPIED:
                v.status, v.request, v.newly_empty = IDLE, None, True
                self.stats["delivered"] += 1
            elif v.status == RELOCATING:
                v.status = IDLE
        for _ in range(self.poisson(self.per_hour * tick_s / 3600)):
            origin, destination = self.rng.sample(self.city.nodes, 2)
            ident = self.next_request
            self.next_request += 1
            self.pending[ident] = (origin, destination, now_s)
            self.event(EVENT.REQUEST_EVENT_KIND_ISSUED, ident, origin, destination, now_s)
            self.stats["issued"] += 1
        for ident, (origin, destination, issued) in sorted(self.pending.items()):
            free = [v for v in self.vehicles if v.empty()]
            best = min(free, key=lambda v: km(self.city, v.next_node(), origin), default=None)
            if best is not None and km(self.city, best.next_node(), origin) <= self.reach_km:
                del self.pending[ident]
                best.status, best.request = TO_PICKUP, (ident, origin, destination)
                best.head_for(self.city, origin)
                self.event(EVENT.REQUEST_EVENT_KIND_MATCHED, ident, origin, destination, issued, best.id)
                self.stats["matched"] += 1
            elif now_s - issued >= max_pool_s:
                del self.pending[ident]
                self.event(EVENT.REQUEST_EVENT_KIND_CANCELLED, ident, origin, destination, issued)
                self.stats["cancelled"] += 1

    def poisson(self, mean: float) -> int:
        k, p, limit = 0, 1.0, math.exp(-mean)
        while True:
            p *= self.rng.random()
            if p <= limit:
                return k
            k += 1

    def apply(self, target) -> bool:
        v = self.vehicles[target.vehicle_id - 1]
        if not v.empty():
            return False  # matched since the snapshot: skipped
        node = v.next_node() if target.reason == common_pb2.TARGET_REASON_STAY else target.node
        v.head_for(self.city, node)
        if target.reason == common_pb2.TARGET_REASON_RELOCATE:
            v.status = RELOCATING
        return True



class DefaultsShown(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` with each option's default, where it has one."""

    def _get_help_string(self, action):
        if action.default in (None, False, argparse.SUPPRESS):
            return action.help
        return super()._get_help_string(action)

def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=DefaultsShown)
    parser.add_argument("--city", required=True, help="directory of amod-sim network --export")
    parser.add_argument("--fleet", default="default", help="deployment name (keys under amod/<FLEET>/)")
    parser.add_argument("--listen", default="tcp/127.0.0.1:7447", help="Zenoh endpoint the nodes connect to")
    parser.add_argument("--connect", help="connect to this endpoint instead (a router)")
    parser.add_argument("--vehicles", type=int, default=100, help="fleet size")
    parser.add_argument("--requests-per-hour", type=float, default=300.0,
                        help="passenger requests issued per hour (Poisson)")
    parser.add_argument("--reach-km", type=float, default=2.0, help="farthest pickup, straight line")
    parser.add_argument("--hours", type=float, default=1.0, help="simulated hours")
    parser.add_argument("--seed", type=int, default=1, help="seed of the fleet, the requests and the run")
    parser.add_argument("--warmup-steps", type=int, default=0,
                        help="upper steps marked Tick.warmup (the data-collection policy)")
    parser.add_argument("--answer-timeout", type=float, default=30.0, help="lockstep wait per tick, s")
    parser.add_argument("--expect-deepc", action="store_true", help="wait for amod-deepc's liveliness too")
    parser.add_argument("--no-clock", action="store_true",
                        help="behave like a real fleet: publish no tick, number the ticks by the wall "
                             "clock (start the nodes with --own-clock --clock-speed X), take the "
                             "targets that came instead of waiting")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="with --no-clock: simulated seconds per wall-clock second")
    parser.add_argument("--untagged-at", type=int, default=0, metavar="SEQ",
                        help="also publish region 0's snapshot of tick SEQ untagged (to see a refusal counted)")
    args = parser.parse_args()

    city = City(args.city)
    tick_s, upper_s = city.timing["t_l_s"], city.timing["t_u_s"]
    ticks = int(args.hours * 3600 / tick_s)
    fleet = Fleet(city, args.vehicles, args.requests_per_hour, args.reach_km, args.seed)
    regions = list(range(city.region_count))

    config = session_config(listen=None if args.connect else args.listen, connect=args.connect)
    with zenoh.open(config) as session:
        bus = FleetBus(session, args.fleet)
        bus.wait_alive("coverage", len(regions))
        if args.expect_deepc:
            bus.wait_alive("deepc", 1)
        answered = applied = skipped = 0
        clock = WallClock(city.timing, args.speed) if args.no_clock else None
        # Without a clock the ticks are numbered by the wall clock, from the
        # next upper-step boundary; with one, from 1 (amod_client.ticks).
        timeline = clock.run(clock.first_tick()) if clock else Timeline.of_run(city.timing)
        started = time.monotonic()
        for n in range(1, ticks + 1):
            seq = timeline.nth(n)
            now_s = (n - 1) * tick_s
            if n > 1:
                fleet.advance(now_s, tick_s, city.timing["t_m_s"])
            if clock:
                clock.wait(seq)
            step = timeline.upper_step_ended(seq)
            warmup = now_s < args.warmup_steps * upper_s
            tick = bus.tick(seq, now_s, step, seed=args.seed, lockstep=not clock, warmup=warmup,
                            last=n == ticks)
            snapshots = [
                fleet_pb2.RegionVehicles(tick_seq=seq, region=r, epoch=bus.epoch,
                                         fleet_size=len(fleet.vehicles))
                for r in regions
            ]
            for v in fleet.vehicles:
                snapshots[city.region_of[v.next_node()]].vehicles.append(v.state(city))
            events = fleet_pb2.RequestEvents(tick_seq=seq, epoch=bus.epoch, events=fleet.events)
            fleet.events = []
            if seq == args.untagged_at:
                session.put(bus.keys.region_vehicles(0), snapshots[0].SerializeToString())
            if clock:
                # Live: the batches that came since, answering the tick before.
                batches = bus.targets(seq - 1, regions, None)
                bus.publish(tick, snapshots, events, clock=False)
                answered += n > 1 and len(batches) == len(regions)
            else:
                bus.publish(tick, snapshots, events)
                batches = bus.targets(seq, regions, args.answer_timeout)
                answered += len(batches) == len(regions)
            for region in sorted(batches):
                for target in batches[region].targets:
                    if fleet.apply(target):
                        applied += 1
                    else:
                        skipped += 1
        time.sleep(1.5)  # the nodes' last rejection counts
        bus.targets(0, [], None)
        summary = {
            "ticks": ticks,
            "ticks_answered": answered,
            "targets_applied": applied,
            "targets_skipped": skipped,
            **fleet.stats,
            "refused_here": len(bus.refused),
            "nodes_reporting_rejections": len(bus.remote_rejections),
            "rejected_by_nodes": sum(bus.remote_rejections.values()),
            "plans": bus.plan_statuses,
            "wall_s": round(time.monotonic() - started, 2),
        }
        bus.close()
    print(json.dumps(summary))
    # Lockstep answers every tick; live (no clock), a late batch is only late.
    return 0 if args.no_clock or answered == ticks else 1


if __name__ == "__main__":
    sys.exit(main())
