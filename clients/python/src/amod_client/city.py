"""The city an amod deployment controls, as ``amod-sim network --export DIR``
writes it (docs/protocol.md, "The city, exported")."""

import heapq
import json
import pathlib
import xml.etree.ElementTree as ET

_NS = "{http://graphml.graphdrawing.org/xmlns}"


class City:
    """Nodes (wire ids), directed edges with travel times and lengths,
    regions, timing."""

    def __init__(self, directory):
        directory = pathlib.Path(directory)
        self.position: dict[int, tuple[float, float]] = {}
        self.out_edges: dict[int, list[tuple[int, float]]] = {}
        # Every edge's length in metres, by (source, target), in file order.
        self.length: dict[tuple[int, int], float] = {}
        self._read_graphml(directory / "network.graphml")
        regions = json.loads((directory / "regions.json").read_text())
        self.region_count: int = regions["count"]
        self.region_of: dict[int, int] = {n["id"]: n["region"] for n in regions["nodes"]}
        self.timing: dict = json.loads((directory / "timing.json").read_text())
        self.nodes: list[int] = list(self.position)

    def _read_graphml(self, path: pathlib.Path) -> None:
        root = ET.parse(path).getroot()
        names = {k.get("id"): k.get("attr.name") for k in root.iter(f"{_NS}key")}
        graph = root.find(f"{_NS}graph")
        if graph is None:
            raise ValueError(f"{path}: no <graph>")
        for node in graph.iter(f"{_NS}node"):
            data = {names[d.get("key")]: d.text for d in node.iter(f"{_NS}data")}
            ident = int(node.get("id"))
            self.position[ident] = (float(data["x"]), float(data["y"]))
            self.out_edges.setdefault(ident, [])
        for edge in graph.iter(f"{_NS}edge"):
            data = {names[d.get("key")]: d.text for d in edge.iter(f"{_NS}data")}
            source, target = int(edge.get("source")), int(edge.get("target"))
            self.out_edges.setdefault(source, []).append((target, float(data["travel_time"])))
            self.length[(source, target)] = float(data["length"])

    def fastest_path(self, source: int, target: int) -> list[int]:
        """The nodes of a fastest path from ``source`` to ``target`` (both
        included; ``[source]`` when they are one), by ``travel_time``."""
        if source == target:
            return [source]
        best = {source: 0.0}
        before: dict[int, int] = {}
        queue = [(0.0, source)]
        while queue:
            time_s, node = heapq.heappop(queue)
            if node == target:
                break
            if time_s > best.get(node, float("inf")):
                continue
            for to, edge_s in self.out_edges.get(node, ()):
                t = time_s + edge_s
                if t < best.get(to, float("inf")):
                    best[to] = t
                    before[to] = node
                    heapq.heappush(queue, (t, to))
        if target not in best:
            raise ValueError(f"no path from {source} to {target}")
        path = [target]
        while path[-1] != source:
            path.append(before[path[-1]])
        return path[::-1]

    def edge_time(self, source: int, target: int) -> float:
        """Travel time of the edge ``source`` → ``target``, seconds."""
        for to, time_s in self.out_edges[source]:
            if to == target:
                return time_s
        raise KeyError(f"no edge {source} -> {target}")
