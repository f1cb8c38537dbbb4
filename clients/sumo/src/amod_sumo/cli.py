"""amod-sumo: SUMO drives, amod's nodes control (docs/sumo.md).

examples:
  amod-sim network --scenario scenarios/builtin.toml --export /tmp/city
  amod-sumo net --city /tmp/city        # /tmp/city/sumo/city.net.xml
  amod-sumo run --city /tmp/city --policy none --hours 1
  amod-sumo run --city /tmp/city --policy lower --hours 1 \\
      --spawn target/release --scenario scenarios/builtin.toml

run prints one JSON summary on stdout (diagnostics on stderr) and exits 1
when a lockstep tick went unanswered.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pathlib
import socket
import subprocess
import sys
import time

POLICIES = ("none", "lower", "upper+lower")


def positive(text: str) -> float:
    """An argparse type: a number above 0."""
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be above 0, not {text}")
    return value


def not_negative(text: str) -> float:
    """An argparse type: a number of 0 or more."""
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, not {text}")
    return value


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def net_command(args: argparse.Namespace) -> int:
    from amod_sumo.network import build

    out = pathlib.Path(args.out or pathlib.Path(args.city) / "sumo")
    built = build(args.city, out)
    print(json.dumps({"net": str(built.net), "junctions": built.junctions, "edges": built.edges,
                      "connections": built.connections, "netconvert_log": str(built.log)}))
    return 0


@contextlib.contextmanager
def spawned_nodes(args: argparse.Namespace, endpoint: str, regions: int, warmup: bool):
    """The policy's nodes from ``--spawn BIN``, connected to ``endpoint``;
    stopped on the way out."""
    procs: list[subprocess.Popen] = []
    env = dict(os.environ, RUST_LOG=os.environ.get("RUST_LOG", "warn"))
    try:
        if args.spawn:
            common = ["--scenario", args.scenario, "--fleet", args.fleet, "--connect", endpoint]
            if args.data_dir:
                common += ["--data-dir", args.data_dir]
            bin_dir = pathlib.Path(args.spawn)
            # As amod-sim composes a policy: its own nodes, and for a warm-up
            # stand-ins of the data-collection policy for the roles it lacks
            # (they fall silent when the warm-up ends).
            region_flags = {"none": ["--expect-plan", "--warmup-only"] if warmup else None,
                            "lower": [], "upper+lower": ["--expect-plan"]}[args.policy]
            if region_flags is not None:
                for region in range(regions):
                    procs.append(subprocess.Popen(
                        [str(bin_dir / "amod-coverage"), *common, "--region", str(region), *region_flags],
                        env=env, stdout=subprocess.DEVNULL))
            planner = (["--data", args.deepc_data] if args.policy == "upper+lower"
                       else ["--warmup-only"] if warmup else None)
            if planner is not None:
                procs.append(subprocess.Popen([str(bin_dir / "amod-deepc"), *common, *planner],
                                              env=env, stdout=subprocess.DEVNULL))
        yield procs
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def run_command(args: argparse.Namespace) -> int:
    import zenoh

    from amod_client.city import City
    from amod_client.fleet import FleetBus, session_config
    from amod_sumo.bridge import Bridge
    from amod_sumo.network import build
    from amod_sumo.replay import Replay
    from amod_sumo.sumo_fleet import SumoFleet

    if args.spawn and not args.scenario:
        print("amod-sumo run: --spawn needs --scenario (the scenario the city was exported from)",
              file=sys.stderr)
        return 2
    if args.spawn and args.policy == "upper+lower" and not args.deepc_data:
        print("amod-sumo run: --spawn with upper+lower needs --deepc-data (from amod-sim collect)",
              file=sys.stderr)
        return 2
    city = City(args.city)
    replay = Replay.read(args.city, set(city.nodes))
    net = pathlib.Path(args.net) if args.net else pathlib.Path(args.city) / "sumo" / "city.net.xml"
    if not net.exists():
        print(f"amod-sumo: building {net} (amod-sumo net)", file=sys.stderr)
        build(args.city, net.parent)
    tick_s = city.timing["t_l_s"]
    # DeePC needs T_ini upper steps of history: upper+lower always runs the
    # scenario's warm-up first (the data-collection policy), as amod-sim does.
    warmup = args.warmup or args.policy == "upper+lower"
    warmup_s = city.timing["warmup"]["s"] if warmup else 0.0
    warmup_ticks = city.timing["warmup"]["ticks"] if warmup else 0
    ticks = round((warmup_s + args.hours * 3600) / tick_s)
    settle = round(args.settle_minutes * 60 / tick_s)
    regions = list(range(city.region_count))
    endpoint = args.connect or args.listen or free_endpoint()
    config = session_config(listen=None if args.connect else endpoint, connect=args.connect)
    with zenoh.open(config) as session, spawned_nodes(args, endpoint, len(regions), warmup):
        bus = FleetBus(session, args.fleet)
        if args.policy != "none" or warmup:
            bus.wait_alive("coverage", len(regions), timeout_s=args.node_timeout)
        if args.policy == "upper+lower" or (warmup and args.spawn):
            bus.wait_alive("deepc", 1, timeout_s=args.node_timeout)
        sumo = SumoFleet(city, str(net), seed=replay.seed, log=args.sumo_log, in_process=args.libsumo)
        try:
            bridge = Bridge(city, sumo, replay.requests, replay.fleet, bus,
                            window=(warmup_s, warmup_s + args.hours * 3600), warmup_ticks=warmup_ticks)
            bridge.settle_fleet()
            summary = bridge.run(ticks, settle_ticks=settle, control=args.policy != "none",
                                 seed=replay.seed, regions=regions, answer_timeout_s=args.answer_timeout)
        finally:
            sumo.close()
        time.sleep(1.0)  # the nodes' last rejection counts
        bus.targets(0, [], None)
        summary = {"policy": args.policy, "city": city.timing.get("scenario"), "seed": replay.seed,
                   "hours": args.hours, "warmup_s": warmup_s, "vehicles": len(replay.fleet), **summary,
                   "rejected_by_nodes": sum(bus.remote_rejections.values()),
                   "refused_here": len(bus.refused), "plans": bus.plan_statuses}
        bus.close()
    print(json.dumps(summary))
    return 1 if summary["ticks_answered"] != summary["ticks_waited"] else 0


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="amod-sumo", description=__doc__.split("\n\n", 1)[0],
                                  epilog=__doc__.split("\n\n", 1)[1],
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = top.add_subparsers(dest="command", required=True)

    net = commands.add_parser("net", help="write the SUMO network of an exported city",
                              description="Plain XML of the exported city, netconvert, and a check "
                                          "that every city node is a junction with its id")
    net.add_argument("--city", required=True, help="directory of amod-sim network --export")
    net.add_argument("--out", help="output directory (default: CITY/sumo)")
    net.set_defaults(func=net_command)

    run = commands.add_parser("run", help="run SUMO as the fleet, controlled over Zenoh",
                              description="SUMO's vehicles serve the exported run's requests; every "
                                          "T_l the bridge publishes the snapshots and, in lockstep, "
                                          "applies the nodes' targets as SUMO routes")
    run.add_argument("--city", required=True,
                     help="directory of amod-sim network --export (with run.json, requests.csv, fleet.csv)")
    run.add_argument("--net", help="SUMO network (default: CITY/sumo/city.net.xml, built if missing)")
    run.add_argument("--policy", choices=POLICIES, default="lower",
                     help="none: no control, publish only; lower: wait for every region node's targets "
                          "each tick; upper+lower: also wait for amod-deepc (default: lower)")
    run.add_argument("--hours", type=positive, default=1.0,
                     help="simulated hours of the window, where the metrics count (default: 1)")
    run.add_argument("--warmup", action="store_true",
                     help="run the scenario's warm-up (timing.json) before the window, its ticks "
                          "marked Tick.warmup (amod-deepc plans random ratios then, the data-collection "
                          "policy); always with upper+lower (DeePC needs T_ini upper steps of history)")
    run.add_argument("--settle-minutes", type=not_negative, default=20.0,
                     help="longest run past the window until its requests are settled (default: 20)")
    run.add_argument("--fleet", default="sumo", help="deployment name: keys under amod/<FLEET>/ (default: sumo)")
    run.add_argument("--listen", help="Zenoh endpoint the nodes connect to (default: a free loopback port)")
    run.add_argument("--connect", help="connect to this endpoint (a router) instead of listening")
    run.add_argument("--spawn", metavar="BIN",
                     help="start the policy's nodes from this directory (amod-coverage per region, "
                          "amod-deepc for upper+lower), connected to the bridge")
    run.add_argument("--scenario", help="with --spawn: the scenario the city was exported from")
    run.add_argument("--data-dir", help="with --spawn: the nodes' data directory (paper networks)")
    run.add_argument("--deepc-data", metavar="FILE",
                     help="with --spawn and upper+lower: DeePC's data (amod-sim collect --out FILE)")
    run.add_argument("--answer-timeout", type=positive, default=30.0,
                     help="lockstep: longest wait for a tick's targets, s (default: 30)")
    run.add_argument("--node-timeout", type=positive, default=60.0,
                     help="longest wait for the nodes' liveliness, s (default: 60)")
    run.add_argument("--sumo-log", help="SUMO's own log file")
    run.add_argument("--libsumo", action="store_true",
                     help="run SUMO inside this process through libsumo (pip install libsumo==1.28.0): "
                          "the same simulation without TraCI's socket round trips")
    run.set_defaults(func=run_command)
    return top


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except (RuntimeError, ValueError, TimeoutError, OSError) as error:
        print(f"amod-sumo {args.command}: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
