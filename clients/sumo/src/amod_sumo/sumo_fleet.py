"""SUMO's vehicles as the fleet, through TraCI (docs/sumo.md, "Vehicles").

Every vehicle of ours is a SUMO vehicle ``v<id>``. It is always either
driving a route of city edges or parked (a parking stop, off the lane) at
the end of the edge into a city node, which is where amod's vehicle
"stands at a node". Sending it somewhere is one route and one parking stop
at the end of the route's last edge; SUMO drives it there (car following,
junction right of way, its own speeds), and the stop's start tells the
bridge that it arrived. Where it is, is read from SUMO every step
(subscriptions): the edge it is on maps onto the city edge of the same
name, so "the node it last passed, the next node, the time to it" come from
SUMO's position.
"""

from __future__ import annotations

import contextlib
import dataclasses
import subprocess
import sys

import traci
import traci.constants as tc
from traci.exceptions import TraCIException

from amod_client.city import City
from amod_sumo.network import binary, edge_id
from amod_sumo.routes import FastestPaths

# A parking stop that outlasts any run, seconds.
PARK_S = 1e9


@dataclasses.dataclass
class Position:
    """Where a SUMO vehicle is, in the city's terms."""

    node: int  # the node it stands at, or the last node it passed
    next_node: int  # the node it stands at, or the one it is heading to
    remaining_s: float  # city time to next_node (0 when standing)


class SumoFleet:
    """A SUMO simulation on the city's network, holding our vehicles."""

    def __init__(self, city: City, net: str, *, seed: int, step_s: float = 1.0,
                 log: str | None = None, label: str = "amod", in_process: bool = False):
        """Starts SUMO on ``net``: a ``sumo`` process spoken to over TraCI's
        socket, or with ``in_process`` SUMO inside this process through
        ``libsumo`` (the same API, no socket round trips; ``pip install
        libsumo==1.28.0``)."""
        self.city, self.step_s, self.label = city, step_s, label
        self.paths = FastestPaths(city)
        command = [binary("sumo"), "-n", str(net), "--step-length", str(step_s), "--seed", str(seed),
                   "--no-step-log", "true", "--begin", "0", "--time-to-teleport", "300",
                   "--collision.action", "warn", "--no-warnings", "true"]
        if log:
            command += ["--log", log]
        if in_process:
            try:
                import libsumo
            except ImportError as error:
                raise RuntimeError("in-process SUMO needs libsumo: pip install libsumo==1.28.0") from error
            libsumo.start(command)
            self.sumo = libsumo
            self.errors: tuple[type[Exception], ...] = (TraCIException, libsumo.TraCIException)
        else:
            # traci prints its connection retries on stdout, where our
            # results go.
            with contextlib.redirect_stdout(sys.stderr):
                traci.start(command, label=label, stdout=subprocess.DEVNULL)
            self.sumo = traci.getConnection(label)
            self.errors = (TraCIException,)
        self.sumo.vehicletype.copy("DEFAULT_VEHTYPE", "amod")
        self.sumo.simulation.subscribe((tc.VAR_STOP_STARTING_VEHICLES_IDS, tc.VAR_ARRIVED_VEHICLES_IDS,
                                        tc.VAR_TELEPORT_STARTING_VEHICLES_IDS))
        # The edge a vehicle parks on to stand at a node: the first into it.
        self.parking_edge: dict[int, tuple[int, int]] = {}
        for source in city.nodes:
            for target, _ in city.out_edges[source]:
                self.parking_edge.setdefault(target, (source, target))
        self.edge_of: dict[str, tuple[int, int]] = {
            edge_id(s, t): (s, t) for (s, t) in city.length}
        self._where: dict[int, tuple[tuple[int, int], float]] = {}  # vehicle -> edge, lane position
        self.parked: dict[int, bool] = {}
        self._watched: set[int] = set()  # driving vehicles read every step
        self._route_end: dict[int, tuple[int, int]] = {}  # the edge each vehicle parks on next
        self._lengths: dict[tuple[int, int], float] = {}
        self._routes = 0
        self.teleports = 0
        self.reinserted = 0
        self.stop_fallbacks = 0

    @staticmethod
    def name(vehicle: int) -> str:
        return f"v{vehicle}"

    def time_s(self) -> float:
        return self.sumo.simulation.getTime()

    def place(self, vehicle: int, node: int) -> None:
        """Adds ``vehicle`` parked at ``node`` (inserted at the next step)."""
        edge = self.parking_edge[node]
        self._routes += 1
        route = f"park{self._routes}"
        self.sumo.route.add(route, [edge_id(*edge)])
        name = self.name(vehicle)
        self.sumo.vehicle.add(name, route, typeID="amod", depart="now", departPos="stop")
        self._park_at_end(name, edge)
        self._where[vehicle] = (edge, self.length(edge))
        self._route_end[vehicle] = edge
        self.parked[vehicle] = False

    def step(self) -> list[int]:
        """One SUMO step; returns the vehicles whose parking stop began (they
        arrived). A vehicle SUMO removed (lost) is put back parked where its
        route ended, and counted: it arrives when that stop begins."""
        self.sumo.simulationStep()
        events = self.sumo.simulation.getSubscriptionResults()
        self.teleports += len(events.get(tc.VAR_TELEPORT_STARTING_VEHICLES_IDS, ()))
        for name, values in self.sumo.vehicle.getAllSubscriptionResults().items():
            road = values.get(tc.VAR_ROAD_ID, "")
            edge = self.edge_of.get(road)
            if edge is not None:
                self._where[int(name[1:])] = (edge, values[tc.VAR_LANEPOSITION])
        arrived = [int(n[1:]) for n in events.get(tc.VAR_STOP_STARTING_VEHICLES_IDS, ())]
        for vehicle in arrived:
            # Parked at its route's end, it stays there: no need to hear
            # from SUMO.
            self.parked[vehicle] = True
            edge = self._route_end[vehicle]
            self._where[vehicle] = (edge, self.length(edge))
            self._watch(vehicle, False)
        lost = [int(n[1:]) for n in events.get(tc.VAR_ARRIVED_VEHICLES_IDS, ())]
        for vehicle in lost:
            self._watched.discard(vehicle)  # SUMO ended its subscription
            self.reinserted += 1
            self.place(vehicle, self._route_end[vehicle][1])
        return arrived

    def refresh(self, vehicles) -> None:
        """Reads the position of every driving vehicle of ``vehicles`` that
        is not followed every step (one serving a passenger or driving to a
        pickup needs it only at a tick)."""
        for vehicle in vehicles:
            if self.parked[vehicle] or vehicle in self._watched:
                continue
            name = self.name(vehicle)
            edge = self.edge_of.get(self.sumo.vehicle.getRoadID(name))
            if edge is not None:
                self._where[vehicle] = (edge, self.sumo.vehicle.getLanePosition(name))

    def position(self, vehicle: int) -> Position:
        """Where ``vehicle`` is, in the city's terms."""
        (source, target), lane_pos = self._where[vehicle]
        if self.parked[vehicle]:
            return Position(node=target, next_node=target, remaining_s=0.0)
        share = 1.0 - min(lane_pos / self.length((source, target)), 1.0)
        return Position(node=source, next_node=target,
                        remaining_s=self.city.edge_time(source, target) * share)

    def drive_to(self, vehicle: int, node: int, follow: bool) -> float:
        """Sends ``vehicle`` to park at ``node`` along the city's fastest
        path from the next node on its way; returns the city's time for the
        trip. A vehicle standing at ``node`` stays. With ``follow`` its
        position is read every step on the way (an empty vehicle, which
        matching may pick), else only when :meth:`refresh` asks."""
        self.refresh((vehicle,))
        edge, _ = self._where[vehicle]
        position = self.position(vehicle)
        if self.parked[vehicle] and position.node == node:
            return 0.0
        path = self.paths.path(position.next_node, node)
        route = [edge] + list(zip(path, path[1:]))
        trip_s = position.remaining_s + sum(self.city.edge_time(s, t) for s, t in route[1:])
        name = self.name(vehicle)
        if self.parked[vehicle]:
            self.sumo.vehicle.resume(name)
            self.parked[vehicle] = False
        else:
            with contextlib.suppress(*self.errors):
                self.sumo.vehicle.replaceStop(name, 0, "")
        self._watch(vehicle, follow)
        self._route_end[vehicle] = self._route_and_park(name, route)
        return trip_s

    def _watch(self, vehicle: int, on: bool) -> None:
        """Subscribes to a driving vehicle's edge and position (read every
        step), or ends it for a parked one."""
        if on == (vehicle in self._watched):
            return
        name = self.name(vehicle)
        if on:
            self.sumo.vehicle.subscribe(name, (tc.VAR_ROAD_ID, tc.VAR_LANEPOSITION))
            self._watched.add(vehicle)
        else:
            self.sumo.vehicle.unsubscribe(name)
            self._watched.discard(vehicle)

    def _route_and_park(self, name: str, route: list[tuple[int, int]]) -> int:
        """Gives ``name`` the route and a parking stop at its end; when SUMO
        cannot stop it there (too close to brake), it drives a loop out of
        the end node and back first. Returns the edge it will park on."""
        self.sumo.vehicle.setRoute(name, [edge_id(*e) for e in route])
        try:
            self._park_at_end(name, route[-1])
            return route[-1]
        except self.errors:
            pass
        end = route[-1][1]
        for after, _ in self.city.out_edges[end]:
            if (after, end) in self.city.length:
                looped = route + [(end, after), (after, end)]
                try:
                    self.sumo.vehicle.setRoute(name, [edge_id(*e) for e in looped])
                    self._park_at_end(name, looped[-1])
                except self.errors:
                    continue
                self.stop_fallbacks += 1
                return looped[-1]
        raise RuntimeError(f"SUMO cannot park {name} at node {end}")

    def _park_at_end(self, name: str, edge: tuple[int, int]) -> None:
        self.sumo.vehicle.setStop(name, edge_id(*edge), pos=self.length(edge), duration=PARK_S,
                                  flags=tc.STOP_PARKING)

    def length(self, edge: tuple[int, int]) -> float:
        """The length of a city edge's lane in SUMO, metres (netconvert
        writes it rounded to 1 cm; a stop past it is refused)."""
        length = self._lengths.get(edge)
        if length is None:
            length = self.sumo.lane.getLength(edge_id(*edge) + "_0")
            self._lengths[edge] = length
        return length

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.sumo.close()
