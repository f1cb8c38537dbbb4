//! Export of a [`Network`] as OSMnx GraphML (what `osmnx.save_graphml` writes
//! and `osmnx.load_graphml` reads), for an outside simulator: the cleaned
//! network exactly, node ids as on the wire, every edge with its travel time.
//!
//! Pure: the text is built in memory, with no clock (no `created_date`) and
//! no file access. Numbers are written in Rust's shortest round-trip form,
//! so that every coordinate, length and travel time reads back bit for bit
//! (with [`crate::graphml::parse`], with Python's `float`).
//!
//! The shape is networkx's for a directed multigraph: `<key>`s first, then
//! `<graph edgedefault="directed">` with the nodes, the edges (`id="0"`, the
//! multigraph key: one edge per ordered node pair) and, last, the graph's
//! own data (`crs` = `epsg:4326`, `created_with`).

use std::fmt::Write;

use quick_xml::escape::partial_escape;

use crate::network::{Edge, Network};

/// The `<key>`s, in the order of their ids `d0`, `d1`, …: (domain, name).
const KEYS: [(&str, &str); 10] = [
    ("graph", "created_with"),
    ("graph", "crs"),
    ("node", "y"),
    ("node", "x"),
    ("node", "street_count"),
    ("edge", "osmid"),
    ("edge", "highway"),
    ("edge", "length"),
    ("edge", "speed_kph"),
    ("edge", "travel_time"),
];

/// The key id of an attribute (`d3` for the node's `x`).
fn key(domain: &str, name: &str) -> String {
    let index = KEYS
        .iter()
        .position(|&k| k == (domain, name))
        .unwrap_or(KEYS.len());
    format!("d{index}")
}

/// What `created_with` says.
pub const CREATED_WITH: &str = concat!("amod-city ", env!("CARGO_PKG_VERSION"));

/// The network as OSMnx GraphML text.
///
/// - Nodes in the network's order (its dense index `0..n`), `id` the OSM
///   node id (the wire's), with `y` (latitude), `x` (longitude) and
///   `street_count` (the number of distinct neighbours, in or out, as OSMnx
///   counts streets).
/// - Edges in the network's order (by source, then target, dense indices),
///   with `osmid` = the edge's position in that order (0, 1, …; not an OSM
///   way id: the network keeps none), `highway` when the edge has classes
///   (a Python list when several, as OSMnx writes them), `length` (m),
///   `speed_kph` ([`Network::edge_kmh`]: the calibrated speed of its class,
///   or its length over its time when the times are fixed) and
///   `travel_time` (s): the edge's [`Edge::time_s`] exactly, the
///   authoritative one (a floored zero-length edge's time is not its
///   length over its speed).
pub fn network_graphml(network: &Network) -> String {
    let nodes = network.nodes();
    let edges = network.edges();
    let mut out = String::with_capacity(200 * nodes.len() + 300 * edges.len());
    out.push_str("<?xml version='1.0' encoding='utf-8'?>\n");
    out.push_str(
        "<graphml xmlns=\"http://graphml.graphdrawing.org/xmlns\" \
         xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" \
         xsi:schemaLocation=\"http://graphml.graphdrawing.org/xmlns \
         http://graphml.graphdrawing.org/xmlns/1.0/graphml.xsd\">\n",
    );
    for (index, (domain, name)) in KEYS.iter().enumerate() {
        let _ = writeln!(
            out,
            "  <key id=\"d{index}\" for=\"{domain}\" attr.name=\"{name}\" attr.type=\"string\" />"
        );
    }
    out.push_str("  <graph edgedefault=\"directed\">\n");
    let street_count = street_counts(network);
    let (y, x, streets) = (
        key("node", "y"),
        key("node", "x"),
        key("node", "street_count"),
    );
    for (node, count) in nodes.iter().zip(&street_count) {
        let _ = writeln!(out, "    <node id=\"{}\">", node.osm_id);
        let _ = writeln!(out, "      <data key=\"{y}\">{}</data>", node.pos.lat);
        let _ = writeln!(out, "      <data key=\"{x}\">{}</data>", node.pos.lon);
        let _ = writeln!(out, "      <data key=\"{streets}\">{count}</data>");
        out.push_str("    </node>\n");
    }
    let keys = [
        key("edge", "osmid"),
        key("edge", "highway"),
        key("edge", "length"),
        key("edge", "speed_kph"),
        key("edge", "travel_time"),
    ];
    for (index, edge) in edges.iter().enumerate() {
        let _ = writeln!(
            out,
            "    <edge source=\"{}\" target=\"{}\" id=\"0\">",
            network.node(edge.from).osm_id,
            network.node(edge.to).osm_id
        );
        let _ = writeln!(out, "      <data key=\"{}\">{index}</data>", keys[0]);
        if let Some(highway) = highway(edge) {
            let _ = writeln!(
                out,
                "      <data key=\"{}\">{}</data>",
                keys[1],
                partial_escape(&highway)
            );
        }
        let _ = writeln!(
            out,
            "      <data key=\"{}\">{}</data>",
            keys[2], edge.length_m
        );
        let _ = writeln!(
            out,
            "      <data key=\"{}\">{}</data>",
            keys[3],
            network.edge_kmh(edge)
        );
        let _ = writeln!(
            out,
            "      <data key=\"{}\">{}</data>",
            keys[4], edge.time_s
        );
        out.push_str("    </edge>\n");
    }
    let _ = writeln!(
        out,
        "    <data key=\"{}\">{}</data>",
        key("graph", "created_with"),
        partial_escape(CREATED_WITH)
    );
    let _ = writeln!(
        out,
        "    <data key=\"{}\">epsg:4326</data>",
        key("graph", "crs")
    );
    out.push_str("  </graph>\n</graphml>\n");
    out
}

/// An edge's classes as OSMnx writes them: one as it is, several as a
/// Python list (`['primary', 'secondary']`); `None` without any.
fn highway(edge: &Edge) -> Option<String> {
    match edge.highway.as_slice() {
        [] => None,
        [one] => Some(one.clone()),
        several => Some(format!(
            "[{}]",
            several
                .iter()
                .map(|class| format!("'{class}'"))
                .collect::<Vec<_>>()
                .join(", ")
        )),
    }
}

/// Every node's number of distinct neighbours, in or out (OSMnx's
/// `street_count`: a two-way street counts once).
fn street_counts(network: &Network) -> Vec<usize> {
    let mut counts = vec![0usize; network.node_count()];
    for edge in network.edges() {
        counts[edge.from as usize] += 1;
        if network.edge(edge.to, edge.from).is_none() {
            counts[edge.to as usize] += 1;
        }
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::LonLat;
    use crate::graphml::{self, RawEdge, RawGraph, RawNode};
    use crate::network::SpeedModel;

    /// A triangle 0 ⇄ 1 → 2 → 0 plus 2 → 1, one edge with two classes and
    /// one with an escaped character.
    fn network() -> Network {
        let nodes = (0..3)
            .map(|i| RawNode {
                osm_id: 9_000_000_000_000 + i,
                pos: LonLat {
                    lon: 114.0 + 0.0011 * i as f64,
                    lat: 22.5 + 0.000_7 * (i * i) as f64,
                },
            })
            .collect();
        let edge = |from, to, length_m: f64, highway: &[&str]| RawEdge {
            from,
            to,
            length_m,
            highway: highway.iter().map(|h| h.to_string()).collect(),
            travel_time_s: None,
        };
        let raw = RawGraph {
            nodes,
            edges: vec![
                edge(0, 1, 113.7, &["primary", "secondary"]),
                edge(1, 0, 113.7, &["primary"]),
                edge(1, 2, 0.0, &[]),
                edge(2, 0, 1.0 / 3.0, &["a&b"]),
                edge(2, 1, 97.25, &["residential"]),
            ],
        };
        let mut speeds = SpeedModel::uniform(17.0 * 1.871_234_5);
        speeds.by_highway.insert("primary".into(), 41.3);
        match Network::from_raw(&raw, &speeds) {
            Ok((network, _)) => network,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn reimports_bit_for_bit_with_fixed_times() -> Result<(), graphml::GraphmlError> {
        let original = network();
        let text = network_graphml(&original);
        let raw = graphml::parse(&text)?;
        let again = match Network::from_raw(&raw, &SpeedModel::uniform(5.0)) {
            Ok((network, _)) => network,
            Err(e) => panic!("{e}"),
        };
        assert!(again.fixed_travel_times());
        assert_eq!(original.nodes(), again.nodes());
        assert_eq!(original.edges(), again.edges());
        Ok(())
    }

    #[test]
    fn has_osmnx_shape() {
        let text = network_graphml(&network());
        assert!(
            text.contains("<key id=\"d1\" for=\"graph\" attr.name=\"crs\" attr.type=\"string\" />")
        );
        assert!(text.contains(
            "<key id=\"d9\" for=\"edge\" attr.name=\"travel_time\" attr.type=\"string\" />"
        ));
        assert!(text.contains("<graph edgedefault=\"directed\">"));
        assert!(text.contains("<data key=\"d1\">epsg:4326</data>\n  </graph>"));
        assert!(text.contains(
            "<edge source=\"9000000000000\" target=\"9000000000001\" id=\"0\">\n      <data key=\"d5\">0</data>\n      <data key=\"d6\">['primary', 'secondary']</data>\n      <data key=\"d7\">113.7</data>\n      <data key=\"d8\">41.3</data>"
        ));
        assert!(text.contains("<data key=\"d6\">a&amp;b</data>"));
        // Every node has two distinct neighbours (node 0: 1 both ways, and
        // 2 inbound only).
        let network = network();
        let node = network.node(1);
        assert!(text.contains(&format!(
            "<node id=\"9000000000001\">\n      <data key=\"d2\">{}</data>\n      <data key=\"d3\">{}</data>\n      <data key=\"d4\">2</data>",
            node.pos.lat, node.pos.lon
        )));
        assert_eq!(street_counts(&network), vec![2, 2, 2]);
    }
}
