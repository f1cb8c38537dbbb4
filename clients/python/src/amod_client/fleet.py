"""The fleet's side of a run (docs/protocol.md, "Connecting another fleet").

``FleetBus`` holds the Zenoh session of an outside fleet: it declares the
fleet's liveliness token, waits for the nodes', publishes each tick's
snapshots and events before the tick itself (all tagged with their message
names), and gathers the nodes' target batches, in lockstep (wait for every
expected region's batch of the tick) or as they come.
"""

import json
import time

import zenoh

from amod.v1 import clock_pb2, control_pb2, fleet_pb2
from amod_client.keys import Keys
from amod_client.ticks import Timeline
from amod_client.wire import RefusedSample, decode_checked, tagged_put


def session_config(listen: str | None = None, connect: str | None = None) -> zenoh.Config:
    """A peer session on explicit endpoints, multicast scouting off (how the
    nodes' ``--listen`` / ``--connect`` flags open theirs)."""
    config = {"mode": "peer", "scouting": {"multicast": {"enabled": False}}}
    if listen:
        config["listen"] = {"endpoints": [listen]}
    if connect:
        config["connect"] = {"endpoints": [connect]}
    return zenoh.Config.from_json5(json.dumps(config))


class WallClock:
    """The tick numbering of a fleet without a clock, as the nodes' own
    clocks count (``--own-clock --clock-speed X``; ``amod_bus::WallClock``):
    tick ``s`` is due at Unix time ``s * T_l / X``; upper steps end where the
    tick rule says (``amod_client.ticks``), ``T_u / T_l`` from timing.json."""

    def __init__(self, timing: dict, speed: float = 1.0):
        if not speed > 0:
            raise ValueError("the clock speed must be positive")
        self.tick_s, self.speed = timing["t_l_s"], speed
        self.per_upper = timing["ticks"]["ticks_per_upper_step"]

    def due_at(self, seq: int) -> float:
        """When tick ``seq`` is due, Unix seconds."""
        return seq * self.tick_s / self.speed

    def first_tick(self, now_s: float | None = None) -> int:
        """The run's first tick: the next upper-step boundary from now (the
        nodes report only whole steps)."""
        now_s = time.time() if now_s is None else now_s
        due = int(now_s * self.speed / self.tick_s)
        return Timeline.wall(self.per_upper).next_boundary_after(due)

    def run(self, first_seq: int) -> Timeline:
        """The timeline of a run starting at tick ``first_seq``."""
        return Timeline.starting_at(self.per_upper, first_seq)

    def wait(self, seq: int) -> None:
        """Sleeps until tick ``seq`` is due (at once if it is)."""
        delay = self.due_at(seq) - time.time()
        if delay > 0:
            time.sleep(delay)


class FleetBus:
    """One run of an outside fleet on the bus of deployment ``fleet``."""

    def __init__(self, session: zenoh.Session, fleet: str, epoch_us: int | None = None):
        self.session = session
        self.keys = Keys(fleet)
        # The run's identity: its start in Unix microseconds, never 0.
        self.epoch = epoch_us or time.time_ns() // 1000
        self._token = session.liveliness().declare_token(self.keys.alive("fleet", f"py-{self.epoch}"))
        self._targets = session.declare_subscriber(self.keys.all_region_targets())
        self._rejections = session.declare_subscriber(self.keys.all_rejections())
        self._plans = session.declare_subscriber(self.keys.plan())
        self.remote_rejections: dict[str, int] = {}
        # The upper layer's plans seen in this run, by solver status name.
        self.plan_statuses: dict[str, int] = {}
        self.refused: list[str] = []

    def alive(self, role: str) -> list[str]:
        """The ids of the nodes of ``role`` whose liveliness token is alive."""
        ids = []
        for reply in self.session.liveliness().get(self.keys.all_alive(role)):
            if reply.ok is not None:
                ids.append(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return ids

    def wait_alive(self, role: str, count: int, timeout_s: float = 30.0) -> None:
        """Waits until ``count`` nodes of ``role`` are alive (each declares its
        token after its subscriptions)."""
        deadline = time.monotonic() + timeout_s
        while len(self.alive(role)) < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{count} {role} node(s) not alive after {timeout_s} s")
            time.sleep(0.1)

    def tick(self, seq: int, sim_time_s: float, upper_step: int, *, seed: int, lockstep: bool,
             warmup: bool = False, last: bool = False) -> clock_pb2.Tick:
        """The tick message of tick ``seq`` (``upper_step`` 0 when none ends)."""
        return clock_pb2.Tick(
            seq=seq, sim_time_ms=round(sim_time_s * 1000), lower_due=True,
            upper_due=upper_step > 0, upper_step=upper_step, run_seed=seed,
            lockstep=lockstep, warmup=warmup, epoch=self.epoch, last=last,
        )

    def publish(self, tick: clock_pb2.Tick, snapshots: list[fleet_pb2.RegionVehicles],
                events: fleet_pb2.RequestEvents, clock: bool = True,
                forecast: control_pb2.DemandForecast | None = None) -> None:
        """Publishes a tick's snapshots (one per region) and events, then a
        demand forecast if given (a fleet that knows its future requests, at
        a tick that ends an upper step), then the tick itself (without a
        clock: ``clock=False``)."""
        for snapshot in snapshots:
            tagged_put(self.session, self.keys.region_vehicles(snapshot.region), snapshot)
        tagged_put(self.session, self.keys.requests(), events)
        if forecast is not None:
            tagged_put(self.session, self.keys.forecast(), forecast)
        if clock:
            tagged_put(self.session, self.keys.clock(), tick)

    def _take_rejections(self) -> None:
        while (sample := self._rejections.try_recv()) is not None:
            try:
                counts = decode_checked(sample, control_pb2.RejectionCounts)
            except RefusedSample as error:
                self.refused.append(str(error))
                continue
            if counts.epoch != self.epoch:
                continue
            node = str(sample.key_expr).split("/rejections/", 1)[-1]
            self.remote_rejections[node] = sum(c.count for c in counts.counts)
        while (sample := self._plans.try_recv()) is not None:
            try:
                plan = decode_checked(sample, control_pb2.TransferPlan)
            except RefusedSample as error:
                self.refused.append(str(error))
                continue
            if plan.epoch == self.epoch:
                name = control_pb2.SolverStatus.Name(plan.status).removeprefix("SOLVER_STATUS_")
                self.plan_statuses[name] = self.plan_statuses.get(name, 0) + 1

    def targets(self, seq: int, regions: list[int], timeout_s: float | None) -> dict[int, control_pb2.TargetBatch]:
        """The region batches answering tick ``seq``: lockstep (``timeout_s``
        set) waits until every region of ``regions`` answered or the time is
        up; otherwise takes those that came. Batches of other ticks or runs
        are dropped."""
        answers: dict[int, control_pb2.TargetBatch] = {}
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            sample = self._targets.try_recv()
            if sample is None:
                if deadline is None or len(answers) == len(regions) or time.monotonic() > deadline:
                    break
                time.sleep(0.0005)
                continue
            try:
                batch = decode_checked(sample, control_pb2.TargetBatch)
            except RefusedSample as error:
                self.refused.append(str(error))
                continue
            region = self.keys.region_of(str(sample.key_expr))
            if batch.epoch == self.epoch and batch.tick_seq == seq and region in regions:
                answers.setdefault(region, batch)
        self._take_rejections()
        return answers

    def close(self) -> None:
        self._token.undeclare()
        self._targets.undeclare()
        self._rejections.undeclare()
        self._plans.undeclare()
