"""The run of ``amod-sim network --export DIR --seed S`` (docs/protocol.md,
"The run, exported"): ``run.json``, ``requests.csv``, ``fleet.csv``."""

from __future__ import annotations

import bisect
import csv
import dataclasses
import json
import pathlib

from amod_sumo.matching import Request


@dataclasses.dataclass
class Replay:
    """The seed, the request stream in issue order, each vehicle's start."""

    seed: int
    requests: list[Request]
    fleet: list[int]  # the node of vehicle i + 1

    @classmethod
    def read(cls, directory: str | pathlib.Path, nodes: set[int]) -> "Replay":
        """Reads the three files, checking them against the city's ``nodes``
        (``ValueError`` naming the file and line otherwise)."""
        directory = pathlib.Path(directory)
        if not (directory / "run.json").exists():
            raise ValueError(f"{directory}: no run.json; export the city with `amod-sim network "
                             "--export DIR` (it writes run.json, requests.csv and fleet.csv too)")
        run = json.loads((directory / "run.json").read_text())
        requests = []
        with open(directory / "requests.csv", newline="") as file:
            for line, row in enumerate(csv.DictReader(file), start=2):
                try:
                    request = Request(int(row["id"]), float(row["issue_s"]), int(row["origin"]),
                                      int(row["destination"]))
                except (KeyError, TypeError, ValueError) as error:
                    raise ValueError(f"requests.csv line {line}: not id,issue_s,origin,destination "
                                     f"({error!r})") from error
                if request.origin not in nodes or request.destination not in nodes:
                    raise ValueError(f"requests.csv line {line}: a node the city does not have")
                if requests and request.issue_s < requests[-1].issue_s:
                    raise ValueError(f"requests.csv line {line}: not in issue order")
                requests.append(request)
        fleet = []
        with open(directory / "fleet.csv", newline="") as file:
            for line, row in enumerate(csv.DictReader(file), start=2):
                try:
                    vehicle, node = int(row["vehicle"]), int(row["node"])
                except (KeyError, TypeError, ValueError) as error:
                    raise ValueError(f"fleet.csv line {line}: not vehicle,node ({error!r})") from error
                if vehicle != len(fleet) + 1 or node not in nodes:
                    raise ValueError(f"fleet.csv line {line}: vehicle ids must run from 1, on city nodes")
                fleet.append(node)
        if len(requests) != run["requests"] or len(fleet) != run["vehicles"]:
            raise ValueError(f"{directory}: requests.csv or fleet.csv does not match run.json")
        return cls(seed=int(run["seed"]), requests=requests, fleet=fleet)


def oracle_counts(requests: list[Request], issue_times: list[float], region_of: dict[int, int],
                  regions: int, first: int, horizon: int, upper_s: float) -> tuple[list[float], list[float]]:
    """The true request counts of upper steps ``first..first + horizon`` by
    origin and by destination region, ``horizon x regions`` row-major (step
    k covers ``[(k - 1) upper_s, k upper_s)``): the oracle forecast amod's
    fleet publishes (``DemandForecast.requests_from`` and ``requests_to``).
    ``issue_times`` are the requests' issue times, sorted."""
    start = (first - 1) * upper_s
    origins, destinations = [0.0] * (horizon * regions), [0.0] * (horizon * regions)
    for request in requests[bisect.bisect_left(issue_times, start):]:
        k = int((request.issue_s - start) // upper_s)
        if k >= horizon:
            break
        origins[k * regions + region_of[request.origin]] += 1
        destinations[k * regions + region_of[request.destination]] += 1
    return origins, destinations
