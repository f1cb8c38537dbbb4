"""The run of ``amod-sim network --export DIR --seed S`` (docs/protocol.md,
"The run, exported"): ``run.json``, ``requests.csv``, ``fleet.csv``."""

from __future__ import annotations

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
                request = Request(int(row["id"]), float(row["issue_s"]), int(row["origin"]),
                                  int(row["destination"]))
                if request.origin not in nodes or request.destination not in nodes:
                    raise ValueError(f"requests.csv line {line}: a node the city does not have")
                if requests and request.issue_s < requests[-1].issue_s:
                    raise ValueError(f"requests.csv line {line}: not in issue order")
                requests.append(request)
        fleet = []
        with open(directory / "fleet.csv", newline="") as file:
            for line, row in enumerate(csv.DictReader(file), start=2):
                if int(row["vehicle"]) != len(fleet) + 1 or int(row["node"]) not in nodes:
                    raise ValueError(f"fleet.csv line {line}: vehicle ids must run from 1, on city nodes")
                fleet.append(int(row["node"]))
        if len(requests) != run["requests"] or len(fleet) != run["vehicles"]:
            raise ValueError(f"{directory}: requests.csv or fleet.csv does not match run.json")
        return cls(seed=int(run["seed"]), requests=requests, fleet=fleet)
