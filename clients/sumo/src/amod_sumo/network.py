"""The SUMO network of an exported city (docs/sumo.md, "The network").

netconvert does not read GraphML, so the city is written as SUMO's plain
XML: one ``<node>`` per city node, its id the wire id and its position
lon/lat (read as geo-coordinates with ``--proj.utm``), and one ``<edge>``
per city edge, id ``<source>_<target>``, one lane, its length and a speed
of length / travel time, so that SUMO's free-flow time of an edge is the
city's. netconvert then runs with every option that would drop or merge a
node of ours turned off (``--junctions.join false``, ``--geometry.remove
false``), without internal junction lanes (a vehicle is always on a city
edge, so its position maps onto the city), and with turnarounds everywhere
(the city lets a vehicle turn back at any node). :func:`check` verifies
that the result has every node id of ours as a junction id and every edge.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import subprocess
import xml.etree.ElementTree as ET

from amod_client.city import City

# The shortest edge SUMO is given, metres: netconvert refuses a zero length,
# and a vehicle needs some room to park at an edge's end.
MIN_LENGTH_M = 0.1

NETCONVERT_OPTIONS = [
    "--proj.utm", "true",
    "--junctions.join", "false",
    "--geometry.remove", "false",
    "--no-internal-links", "true",
    "--no-turnarounds", "false",
    "--no-turnarounds.geometry", "false",
    "--no-turnarounds.fringe", "false",
    "--no-turnarounds.except-deadend", "false",
    "--tls.guess", "false",
]


def edge_id(source: int, target: int) -> str:
    """The SUMO edge id of the city edge ``source`` -> ``target``."""
    return f"{source}_{target}"


def sumo_home() -> str:
    """SUMO's home: ``$SUMO_HOME``, else the ``eclipse-sumo`` package's
    folder (set into the environment, where SUMO's tools look for it)."""
    home = os.environ.get("SUMO_HOME")
    if not home:
        try:
            import sumo  # the eclipse-sumo wheel
        except ImportError as error:
            raise RuntimeError("SUMO not found: pip install eclipse-sumo, or set SUMO_HOME") from error
        home = sumo.SUMO_HOME
        os.environ["SUMO_HOME"] = home
    return home


def binary(name: str) -> str:
    """The path of SUMO's program ``name`` (``sumo``, ``netconvert``)."""
    path = pathlib.Path(sumo_home()) / "bin" / name
    if not path.exists():
        raise RuntimeError(f"{path}: no such SUMO program")
    return str(path)


def plain_xml(city: City) -> tuple[str, str]:
    """The city as plain XML: the ``.nod.xml`` and ``.edg.xml`` texts."""
    nodes = ["<nodes>"]
    for node in city.nodes:
        lon, lat = city.position[node]
        nodes.append(f'    <node id="{node}" x="{lon!r}" y="{lat!r}" type="priority"/>')
    nodes.append("</nodes>\n")
    edges = ["<edges>"]
    for source in city.nodes:
        for target, time_s in city.out_edges[source]:
            length = max(city.length[(source, target)], MIN_LENGTH_M)
            speed = length / time_s
            # Ids are digits and '_': nothing to escape.
            edges.append(
                f'    <edge id="{edge_id(source, target)}" from="{source}" to="{target}" '
                f'numLanes="1" length="{length!r}" speed="{speed!r}"/>'
            )
    edges.append("</edges>\n")
    return "\n".join(nodes), "\n".join(edges)


@dataclasses.dataclass
class Built:
    """A SUMO network made from a city."""

    net: pathlib.Path
    junctions: int
    edges: int
    connections: int
    log: pathlib.Path


def build(city_dir: str | os.PathLike, out_dir: str | os.PathLike) -> Built:
    """Writes ``city.nod.xml``, ``city.edg.xml`` and ``city.net.xml`` for the
    city exported in ``city_dir`` into ``out_dir``, checks the result and
    returns what it holds. netconvert's messages go to ``netconvert.log``."""
    city = City(city_dir)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nod, edg = plain_xml(city)
    (out / "city.nod.xml").write_text(nod)
    (out / "city.edg.xml").write_text(edg)
    net = out / "city.net.xml"
    log = out / "netconvert.log"
    with open(log, "w") as messages:
        done = subprocess.run(
            [binary("netconvert"), "--node-files", str(out / "city.nod.xml"),
             "--edge-files", str(out / "city.edg.xml"), *NETCONVERT_OPTIONS, "-o", str(net)],
            stdout=messages, stderr=subprocess.STDOUT, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"netconvert failed (exit {done.returncode}); see {log}")
    return check(city, net, log)


def check(city: City, net: pathlib.Path, log: pathlib.Path) -> Built:
    """Verifies that ``net`` has a junction for every city node, with its id,
    and an edge for every city edge, and that no edge of ours lost its
    length; raises ``RuntimeError`` naming what is missing."""
    junctions, edges, connections = set(), {}, 0
    for _, element in ET.iterparse(net):
        if element.tag == "junction" and element.get("type") != "internal":
            junctions.add(element.get("id"))
        elif element.tag == "edge" and element.get("function") != "internal":
            lane = element.find("lane")
            edges[element.get("id")] = float(lane.get("length")) if lane is not None else -1.0
        elif element.tag == "connection":
            connections += 1
        if element.tag in ("junction", "edge", "connection"):
            element.clear()
    missing_nodes = [n for n in city.nodes if str(n) not in junctions]
    if missing_nodes:
        raise RuntimeError(f"{net}: {len(missing_nodes)} city nodes are no junction, e.g. {missing_nodes[:3]}")
    missing_edges, wrong_length = [], []
    for (source, target), length in city.length.items():
        name = edge_id(source, target)
        if name not in edges:
            missing_edges.append(name)
        elif abs(edges[name] - max(length, MIN_LENGTH_M)) > 0.01:
            wrong_length.append(name)
    if missing_edges:
        raise RuntimeError(f"{net}: {len(missing_edges)} city edges missing, e.g. {missing_edges[:3]}")
    if wrong_length:
        raise RuntimeError(f"{net}: {len(wrong_length)} edges changed length, e.g. {wrong_length[:3]}")
    return Built(net=net, junctions=len(junctions), edges=len(edges), connections=connections, log=log)
