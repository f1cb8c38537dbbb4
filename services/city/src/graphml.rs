//! Import of OSMnx GraphML road networks (`osmnx.save_graphml`).
//!
//! Reads nodes with `x` (longitude) and `y` (latitude), and directed edges with
//! `length` (metres), `highway` and `travel_time` (seconds; every edge or
//! none, see *Travel times* below). OSMnx writes some attributes as Python-list
//! strings (`"['primary', 'secondary']"`); [`python_list`] splits them. Missing
//! optional attributes are tolerated: an edge without `length` gets the
//! great-circle distance of its ends, one without `highway` gets no class.
//! Malformed input gives a [`GraphmlError`] naming the element, never a panic.
//!
//! # Travel times
//!
//! When the edges carry OSMnx's `travel_time` (seconds; `amod-sim network
//! --export` writes it), those times are the network's, used as they are:
//! no speed model, no calibration. Either every edge of the file has one or
//! none: a file where only some have it is refused
//! ([`GraphmlError::PartialTravelTime`], naming the first edge without),
//! never completed from a speed model, since a mix of two sources of times
//! cannot be calibrated as one and is more likely a damaged file than a
//! design. A `travel_time` is checked like a `length`: a number, not
//! negative, at most [`MAX_EDGE_TIME_S`] ([`GraphmlError::BadTravelTime`]).

use std::collections::HashMap;

use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};

use crate::geo::{LonLat, haversine_m};

mod travel_time;

pub use travel_time::MAX_EDGE_TIME_S;

/// A node as read from the file.
#[derive(Debug, Clone, PartialEq)]
pub struct RawNode {
    /// OSM id (the GraphML node id).
    pub osm_id: u64,
    /// Position.
    pub pos: LonLat,
}

/// A directed edge as read from the file; endpoints index [`RawGraph::nodes`].
#[derive(Debug, Clone, PartialEq)]
pub struct RawEdge {
    /// Index of the source node.
    pub from: usize,
    /// Index of the target node.
    pub to: usize,
    /// Length in metres.
    pub length_m: f64,
    /// Highway classes (several when OSMnx merged ways of different classes).
    pub highway: Vec<String>,
    /// Travel time, seconds, when the file gives one (`travel_time`): used as
    /// it is, with no speed model (see the [module](self#travel-times)).
    pub travel_time_s: Option<f64>,
}

/// A road graph before any cleaning (every node and edge of the file).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawGraph {
    /// Nodes in file order.
    pub nodes: Vec<RawNode>,
    /// Edges in file order; an undirected file yields both directions.
    pub edges: Vec<RawEdge>,
}

/// What is wrong with a GraphML file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphmlError {
    /// The XML itself is broken.
    #[error("malformed XML at byte {position}: {message}")]
    Xml {
        /// Byte offset of the error.
        position: u64,
        /// The parser's message.
        message: String,
    },
    /// The file ends before its elements are closed.
    #[error("file is truncated: it ends inside {open}")]
    Truncated {
        /// The elements left open, outermost first, e.g.
        /// `<graphml> > <graph> > <edge source="1" target="2">`.
        open: String,
    },
    /// There is no `<graph>` element, or it has no node.
    #[error("the graph is empty: no <node> element found")]
    Empty,
    /// A node id is not an unsigned integer (OSM ids are).
    #[error("<node id={id:?}>: the id is not an OSM node id (an unsigned integer)")]
    BadNodeId {
        /// The id as written.
        id: String,
    },
    /// Two nodes share an id.
    #[error("<node id=\"{id}\"> appears twice")]
    DuplicateNode {
        /// The id.
        id: u64,
    },
    /// A node lacks its `x` or `y` attribute.
    #[error("<node id=\"{id}\"> has no `{attribute}` (coordinate) data")]
    MissingCoordinate {
        /// The node's id.
        id: u64,
        /// `x` or `y`.
        attribute: &'static str,
    },
    /// An attribute that must be a number is not.
    #[error("{element}: `{attribute}` = {value:?} is not a finite number")]
    NotANumber {
        /// The element, e.g. `<node id="5">`.
        element: String,
        /// The attribute name.
        attribute: String,
        /// The text found.
        value: String,
    },
    /// A coordinate is outside the WGS84 range.
    #[error("<node id=\"{id}\">: coordinate ({lon}, {lat}) is outside WGS84 range")]
    CoordinateOutOfRange {
        /// The node's id.
        id: u64,
        /// Longitude read.
        lon: f64,
        /// Latitude read.
        lat: f64,
    },
    /// An edge names a node that the file does not define.
    #[error(
        "<edge source=\"{source_id}\" target=\"{target_id}\">: node \"{missing}\" is not defined"
    )]
    UnknownNode {
        /// The edge's source attribute.
        source_id: String,
        /// The edge's target attribute.
        target_id: String,
        /// The endpoint that is missing.
        missing: String,
    },
    /// An element lacks a required XML attribute.
    #[error("{element} has no `{attribute}` attribute")]
    MissingAttribute {
        /// The element.
        element: String,
        /// The attribute.
        attribute: &'static str,
    },
    /// An edge's length is negative or above [`MAX_EDGE_LENGTH_M`].
    #[error(
        "<edge source=\"{source_id}\" target=\"{target_id}\">: length {length} m is negative or longer than 1000 km"
    )]
    BadLength {
        /// The edge's source attribute.
        source_id: String,
        /// The edge's target attribute.
        target_id: String,
        /// The length read.
        length: f64,
    },
    /// An edge's travel time is negative or above [`MAX_EDGE_TIME_S`].
    #[error(
        "<edge source=\"{source_id}\" target=\"{target_id}\">: travel_time {seconds} s is negative or longer than a day"
    )]
    BadTravelTime {
        /// The edge's source attribute.
        source_id: String,
        /// The edge's target attribute.
        target_id: String,
        /// The travel time read.
        seconds: f64,
    },
    /// Some edges carry `travel_time` and this one does not.
    #[error(
        "<edge source=\"{source_id}\" target=\"{target_id}\"> has no travel_time while {with} of the file's {edges} edges have one: give it to every edge (times used as they are) or to none (times from the scenario's speeds)"
    )]
    PartialTravelTime {
        /// The source attribute of the first edge without a travel time.
        source_id: String,
        /// Its target attribute.
        target_id: String,
        /// Edges of the file with a travel time.
        with: usize,
        /// Edges of the file.
        edges: usize,
    },
}

/// The longest edge a GraphML file may hold, metres (1000 km): past it the
/// calibrated speeds and offered load stop being finite.
pub const MAX_EDGE_LENGTH_M: f64 = 1_000_000.0;

/// Splits a value that OSMnx may have written as a Python list
/// (`"['primary', 'secondary']"`) into its items; a plain value is one item.
pub fn python_list(value: &str) -> Vec<String> {
    let trimmed = value.trim();
    match trimmed
        .strip_prefix('[')
        .and_then(|rest| rest.strip_suffix(']'))
    {
        Some(inner) => inner
            .split(',')
            .map(|item| item.trim().trim_matches(['\'', '"']).trim().to_owned())
            .filter(|item| !item.is_empty())
            .collect(),
        None if trimmed.is_empty() => Vec::new(),
        None => vec![trimmed.to_owned()],
    }
}

/// Parses a number, accepting a Python list of numbers (the smallest is taken,
/// which for `length` is the conservative reading of a merged edge).
fn number(value: &str) -> Option<f64> {
    python_list(value)
        .iter()
        .map(|item| item.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<Vec<f64>>>()?
        .into_iter()
        .reduce(f64::min)
}

#[derive(Debug)]
enum Open {
    Node { id: String },
    Edge { source: String, target: String },
}

#[derive(Debug, Default)]
struct PendingEdge {
    source: String,
    target: String,
    data: HashMap<String, String>,
}

/// Parses GraphML text.
pub fn parse(text: &str) -> Result<RawGraph, GraphmlError> {
    let mut reader = Reader::from_str(text);
    reader.config_mut().trim_text(true);
    reader.config_mut().check_end_names = true;
    let mut state = ParseState {
        directed: true,
        ..ParseState::default()
    };
    loop {
        let position = reader.buffer_position();
        let event = reader.read_event().map_err(|e| GraphmlError::Xml {
            position,
            message: e.to_string(),
        })?;
        match event {
            Event::Start(ref e) => state.start(e, false)?,
            Event::Empty(ref e) => state.start(e, true)?,
            Event::Text(t) if state.data_key.is_some() => {
                let text = t.unescape().map_err(|e| GraphmlError::Xml {
                    position,
                    message: e.to_string(),
                })?;
                state.data_text.push_str(&text);
            }
            Event::CData(t) if state.data_key.is_some() => {
                state.data_text.push_str(&String::from_utf8_lossy(&t));
            }
            Event::End(e) => state.end(e.name().as_ref()),
            Event::Eof => break,
            _ => {}
        }
    }
    if !state.stack.is_empty() {
        // The path of open elements, outermost first, e.g.
        // `<graphml> > <graph> > <node id="5"> > <data key="d4">`.
        return Err(GraphmlError::Truncated {
            open: state.stack.join(" > "),
        });
    }
    build(state.nodes, state.edges, state.directed)
}

/// What the parser holds between events.
#[derive(Default)]
struct ParseState {
    /// Key id -> attribute name, per domain.
    node_keys: HashMap<String, String>,
    edge_keys: HashMap<String, String>,
    directed: bool,
    /// The open elements, described for errors.
    stack: Vec<String>,
    open: Option<Open>,
    data_key: Option<String>,
    data_text: String,
    node_data: HashMap<String, String>,
    nodes: Vec<(String, HashMap<String, String>)>,
    edges: Vec<PendingEdge>,
    edge_data: HashMap<String, String>,
}

impl ParseState {
    /// An element opens (or is `empty`: opens and closes).
    fn start(&mut self, e: &BytesStart<'_>, empty: bool) -> Result<(), GraphmlError> {
        let name = String::from_utf8_lossy(e.name().as_ref()).into_owned();
        let describe = describe(&name, e);
        let required = |key: &'static str| attribute(e, key).ok_or_else(|| missing(&describe, key));
        match name.as_str() {
            "key" => {
                let id = required("id")?;
                let attr_name = required("attr.name")?;
                match attribute(e, "for").unwrap_or_default().as_str() {
                    "node" => {
                        self.node_keys.insert(id, attr_name);
                    }
                    "edge" => {
                        self.edge_keys.insert(id, attr_name);
                    }
                    "all" => {
                        self.node_keys.insert(id.clone(), attr_name.clone());
                        self.edge_keys.insert(id, attr_name);
                    }
                    _ => {}
                }
            }
            "graph" => {
                self.directed = attribute(e, "edgedefault").as_deref() != Some("undirected");
            }
            "node" => {
                let id = required("id")?;
                if empty {
                    self.nodes.push((id, HashMap::new()));
                } else {
                    self.node_data.clear();
                    self.open = Some(Open::Node { id });
                }
            }
            "edge" => {
                let (source, target) = (required("source")?, required("target")?);
                if empty {
                    self.edges.push(PendingEdge {
                        source,
                        target,
                        data: HashMap::new(),
                    });
                } else {
                    self.edge_data.clear();
                    self.open = Some(Open::Edge { source, target });
                }
            }
            "data" if !empty => {
                self.data_key = attribute(e, "key");
                self.data_text.clear();
            }
            _ => {}
        }
        if !empty {
            self.stack.push(describe);
        }
        Ok(())
    }

    /// The element `name` closes.
    fn end(&mut self, name: &[u8]) {
        self.stack.pop();
        match name {
            b"data" => {
                if let Some(key) = self.data_key.take() {
                    let value = std::mem::take(&mut self.data_text);
                    let (keys, data) = match &self.open {
                        Some(Open::Node { .. }) => (&self.node_keys, &mut self.node_data),
                        Some(Open::Edge { .. }) => (&self.edge_keys, &mut self.edge_data),
                        None => return,
                    };
                    if let Some(attr) = keys.get(&key) {
                        data.insert(attr.clone(), value);
                    }
                }
            }
            b"node" => {
                if let Some(Open::Node { id }) = self.open.take() {
                    self.nodes.push((id, std::mem::take(&mut self.node_data)));
                }
            }
            b"edge" => {
                if let Some(Open::Edge { source, target }) = self.open.take() {
                    self.edges.push(PendingEdge {
                        source,
                        target,
                        data: std::mem::take(&mut self.edge_data),
                    });
                }
            }
            _ => {}
        }
    }
}

fn build(
    nodes: Vec<(String, HashMap<String, String>)>,
    edges: Vec<PendingEdge>,
    directed: bool,
) -> Result<RawGraph, GraphmlError> {
    if nodes.is_empty() {
        return Err(GraphmlError::Empty);
    }
    let mut graph = RawGraph::default();
    let mut index: HashMap<String, usize> = HashMap::with_capacity(nodes.len());
    for (id_text, data) in nodes {
        let osm_id: u64 = id_text
            .trim()
            .parse()
            .map_err(|_| GraphmlError::BadNodeId {
                id: id_text.clone(),
            })?;
        let element = format!("<node id=\"{osm_id}\">");
        let coordinate = |attribute: &'static str| -> Result<f64, GraphmlError> {
            let text = data.get(attribute).ok_or(GraphmlError::MissingCoordinate {
                id: osm_id,
                attribute,
            })?;
            text.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| GraphmlError::NotANumber {
                    element: element.clone(),
                    attribute: attribute.to_owned(),
                    value: text.clone(),
                })
        };
        let pos = LonLat {
            lon: coordinate("x")?,
            lat: coordinate("y")?,
        };
        if !(-180.0..=180.0).contains(&pos.lon) || !(-90.0..=90.0).contains(&pos.lat) {
            return Err(GraphmlError::CoordinateOutOfRange {
                id: osm_id,
                lon: pos.lon,
                lat: pos.lat,
            });
        }
        if index.insert(id_text, graph.nodes.len()).is_some() {
            return Err(GraphmlError::DuplicateNode { id: osm_id });
        }
        graph.nodes.push(RawNode { osm_id, pos });
    }
    let mut census = travel_time::Census::default();
    for edge in edges {
        let lookup = |id: &str| {
            index
                .get(id)
                .copied()
                .ok_or_else(|| GraphmlError::UnknownNode {
                    source_id: edge.source.clone(),
                    target_id: edge.target.clone(),
                    missing: id.to_owned(),
                })
        };
        let from = lookup(&edge.source)?;
        let to = lookup(&edge.target)?;
        let length_m = match edge.data.get("length") {
            Some(text) => number(text).ok_or_else(|| GraphmlError::NotANumber {
                element: format!(
                    "<edge source=\"{}\" target=\"{}\">",
                    edge.source, edge.target
                ),
                attribute: "length".to_owned(),
                value: text.clone(),
            })?,
            None => haversine_m(graph.nodes[from].pos, graph.nodes[to].pos),
        };
        if !(0.0..=MAX_EDGE_LENGTH_M).contains(&length_m) {
            return Err(GraphmlError::BadLength {
                source_id: edge.source.clone(),
                target_id: edge.target.clone(),
                length: length_m,
            });
        }
        let highway = edge
            .data
            .get("highway")
            .map(|h| python_list(h))
            .unwrap_or_default();
        let travel_time_s = travel_time::read(&edge.source, &edge.target, &edge.data)?;
        census.count(&edge.source, &edge.target, travel_time_s);
        if !directed {
            graph.edges.push(RawEdge {
                from: to,
                to: from,
                length_m,
                highway: highway.clone(),
                travel_time_s,
            });
        }
        graph.edges.push(RawEdge {
            from,
            to,
            length_m,
            highway,
            travel_time_s,
        });
    }
    census.all_or_none()?;
    Ok(graph)
}

fn attribute(e: &BytesStart<'_>, name: &str) -> Option<String> {
    e.attributes()
        .flatten()
        .find(|a| a.key.as_ref() == name.as_bytes())
        .and_then(|a| a.unescape_value().ok().map(|v| v.into_owned()))
}

fn missing(element: &str, attribute: &'static str) -> GraphmlError {
    GraphmlError::MissingAttribute {
        element: element.to_owned(),
        attribute,
    }
}

/// A short description of an element for error messages.
fn describe(name: &str, e: &BytesStart<'_>) -> String {
    match name {
        "node" => format!("<node id=\"{}\">", attribute(e, "id").unwrap_or_default()),
        "edge" => format!(
            "<edge source=\"{}\" target=\"{}\">",
            attribute(e, "source").unwrap_or_default(),
            attribute(e, "target").unwrap_or_default()
        ),
        "data" => format!("<data key=\"{}\">", attribute(e, "key").unwrap_or_default()),
        other => format!("<{other}>"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = r#"<?xml version='1.0' encoding='utf-8'?>
<graphml xmlns="http://graphml.graphdrawing.org/xmlns">
  <key id="d0" for="node" attr.name="y" attr.type="string" />
  <key id="d1" for="node" attr.name="x" attr.type="string" />
  <key id="d2" for="edge" attr.name="length" attr.type="string" />
  <key id="d3" for="edge" attr.name="highway" attr.type="string" />
  <graph edgedefault="directed">
"#;

    fn node(id: u64, lon: f64, lat: f64) -> String {
        format!(
            "<node id=\"{id}\"><data key=\"d0\">{lat}</data><data key=\"d1\">{lon}</data></node>\n"
        )
    }

    fn doc(body: &str) -> String {
        format!("{HEADER}{body}</graph></graphml>")
    }

    #[test]
    fn reads_nodes_edges_and_python_lists() -> Result<(), GraphmlError> {
        let body = format!(
            "{}{}<edge source=\"1\" target=\"2\"><data key=\"d2\">120.5</data><data key=\"d3\">['primary', 'secondary']</data></edge>\n\
             <edge source=\"2\" target=\"1\"><data key=\"d2\">[130.0, 125.0]</data></edge>",
            node(1, 114.0, 22.5),
            node(2, 114.001, 22.5)
        );
        let g = parse(&doc(&body))?;
        assert_eq!(g.nodes.len(), 2);
        assert_eq!(g.nodes[1].osm_id, 2);
        assert_eq!(g.edges.len(), 2);
        assert_eq!(g.edges[0].length_m, 120.5);
        assert_eq!(g.edges[0].highway, vec!["primary", "secondary"]);
        // A list of lengths: the shortest.
        assert_eq!(g.edges[1].length_m, 125.0);
        assert!(g.edges[1].highway.is_empty());
        Ok(())
    }

    #[test]
    fn missing_length_falls_back_to_great_circle_distance() -> Result<(), GraphmlError> {
        let body = format!(
            "{}{}<edge source=\"1\" target=\"2\"/>",
            node(1, 114.0, 22.5),
            node(2, 114.0, 22.501)
        );
        let g = parse(&doc(&body))?;
        assert!(
            (g.edges[0].length_m - 111.2).abs() < 0.5,
            "{}",
            g.edges[0].length_m
        );
        Ok(())
    }

    #[test]
    fn a_negative_or_absurd_length_is_refused_with_its_edge() {
        for length in ["-5.0", "1e300", "2000000"] {
            let body = format!(
                "{}{}<edge source=\"1\" target=\"2\"><data key=\"d2\">{length}</data></edge>",
                node(1, 114.0, 22.5),
                node(2, 114.001, 22.5)
            );
            let error = parse(&doc(&body)).err().map(|e| e.to_string());
            assert!(
                error
                    .as_deref()
                    .is_some_and(|e| e.contains("source=\"1\" target=\"2\"")),
                "{length}: {error:?}"
            );
        }
    }

    #[test]
    fn undirected_graphs_get_both_directions() -> Result<(), GraphmlError> {
        let text = doc(&format!(
            "{}{}<edge source=\"1\" target=\"2\"><data key=\"d2\">10</data></edge>",
            node(1, 114.0, 22.5),
            node(2, 114.0, 22.501)
        ))
        .replace("edgedefault=\"directed\"", "edgedefault=\"undirected\"");
        let g = parse(&text)?;
        let mut pairs: Vec<(usize, usize)> = g.edges.iter().map(|e| (e.from, e.to)).collect();
        pairs.sort();
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
        Ok(())
    }

    #[test]
    fn truncated_file_names_the_open_element() {
        let full = doc(&format!(
            "{}{}<edge source=\"1\" target=\"2\"><data key=\"d2\">10</data></edge>",
            node(1, 114.0, 22.5),
            node(2, 114.0, 22.501)
        ));
        let cut = &full[..full.find("</edge>").unwrap_or(full.len())];
        match parse(cut) {
            Err(GraphmlError::Truncated { open }) => {
                assert_eq!(
                    open,
                    "<graphml> > <graph> > <edge source=\"1\" target=\"2\">"
                )
            }
            other => panic!("expected Truncated, got {other:?}"),
        }
        // Cut in the middle of a tag: still an error, never a panic.
        let cut = &full[..full.find("target=").unwrap_or(full.len())];
        assert!(parse(cut).is_err());
    }

    #[test]
    fn non_numeric_coordinate_names_the_node() {
        let text = doc(&node(7, 114.0, 22.5).replace("22.5", "north"));
        assert_eq!(
            parse(&text),
            Err(GraphmlError::NotANumber {
                element: "<node id=\"7\">".into(),
                attribute: "y".into(),
                value: "north".into()
            })
        );
    }

    #[test]
    fn edge_to_unknown_node_is_named() {
        let text = doc(&format!(
            "{}<edge source=\"1\" target=\"99\"/>",
            node(1, 114.0, 22.5)
        ));
        assert_eq!(
            parse(&text),
            Err(GraphmlError::UnknownNode {
                source_id: "1".into(),
                target_id: "99".into(),
                missing: "99".into()
            })
        );
    }

    #[test]
    fn empty_graph_is_refused() {
        assert_eq!(parse(&doc("")), Err(GraphmlError::Empty));
        assert_eq!(parse(""), Err(GraphmlError::Empty));
    }

    #[test]
    fn other_malformed_inputs_are_errors() {
        let text = doc(&node(3, 114.0, 22.5).replace("<data key=\"d1\">114</data>", ""));
        assert_eq!(
            parse(&text),
            Err(GraphmlError::MissingCoordinate {
                id: 3,
                attribute: "x"
            })
        );
        let text = doc(&node(3, 114.0, 22.5).replace("id=\"3\"", "id=\"abc\""));
        assert!(matches!(parse(&text), Err(GraphmlError::BadNodeId { .. })));
        let text = doc(&format!("{}{}", node(3, 114.0, 22.5), node(3, 114.1, 22.5)));
        assert_eq!(parse(&text), Err(GraphmlError::DuplicateNode { id: 3 }));
        let text = doc(&format!(
            "{}{}<edge source=\"3\" target=\"4\"><data key=\"d2\">far</data></edge>",
            node(3, 114.0, 22.5),
            node(4, 114.1, 22.5)
        ));
        assert!(
            matches!(parse(&text), Err(GraphmlError::NotANumber { attribute, .. }) if attribute == "length")
        );
        assert!(matches!(
            parse("<graphml><graph></graphml>"),
            Err(GraphmlError::Xml { .. })
        ));
    }

    /// A doc whose edges carry `travel_time` (key d4).
    fn timed(edges: &str) -> String {
        doc(&format!("{}{}{edges}", node(1, 114.0, 22.5), node(2, 114.001, 22.5))).replace(
            "  <graph",
            "  <key id=\"d4\" for=\"edge\" attr.name=\"travel_time\" attr.type=\"string\" />\n  <graph",
        )
    }

    #[test]
    fn travel_time_is_read_when_present() -> Result<(), GraphmlError> {
        let g = parse(&timed(
            "<edge source=\"1\" target=\"2\"><data key=\"d2\">120.5</data><data key=\"d4\">9.123456789012345</data></edge>\n\
             <edge source=\"2\" target=\"1\"><data key=\"d4\">0</data></edge>",
        ))?;
        assert_eq!(g.edges[0].travel_time_s, Some(9.123456789012345));
        assert_eq!(g.edges[1].travel_time_s, Some(0.0));
        // And it is the network's time, whatever the speeds.
        let (network, _) =
            match crate::network::Network::from_raw(&g, &crate::network::SpeedModel::uniform(50.0))
            {
                Ok(built) => built,
                Err(e) => panic!("{e}"),
            };
        assert!(network.fixed_travel_times());
        assert_eq!(
            network.edge(0, 1).map(|e| e.time_s),
            Some(9.123456789012345)
        );
        // Without travel_time, none is read.
        let g = parse(&doc(&format!(
            "{}{}<edge source=\"1\" target=\"2\"/>",
            node(1, 114.0, 22.5),
            node(2, 114.001, 22.5)
        )))?;
        assert_eq!(g.edges[0].travel_time_s, None);
        Ok(())
    }

    #[test]
    fn a_bad_travel_time_is_refused_with_its_edge() {
        for value in ["-1.5", "nan", "inf", "fast", "1e300", "86400.5"] {
            let text = timed(&format!(
                "<edge source=\"2\" target=\"1\"><data key=\"d4\">3</data></edge>\n\
                 <edge source=\"1\" target=\"2\"><data key=\"d4\">{value}</data></edge>"
            ));
            let error = parse(&text);
            assert!(
                matches!(
                    &error,
                    Err(GraphmlError::BadTravelTime { source_id, target_id, .. })
                        if source_id == "1" && target_id == "2"
                ) || matches!(
                    &error,
                    Err(GraphmlError::NotANumber { element, attribute, .. })
                        if element == "<edge source=\"1\" target=\"2\">" && attribute == "travel_time"
                ),
                "{value}: {error:?}"
            );
            let message = error.err().map(|e| e.to_string()).unwrap_or_default();
            assert!(
                message.contains("<edge source=\"1\" target=\"2\">")
                    && message.contains("travel_time"),
                "{value}: {message}"
            );
        }
    }

    #[test]
    fn travel_time_on_some_edges_only_is_refused_naming_the_first_without() {
        let text = timed(
            "<edge source=\"1\" target=\"2\"><data key=\"d4\">3</data></edge>\n\
             <edge source=\"2\" target=\"1\"><data key=\"d2\">10</data></edge>",
        );
        assert_eq!(
            parse(&text),
            Err(GraphmlError::PartialTravelTime {
                source_id: "2".into(),
                target_id: "1".into(),
                with: 1,
                edges: 2
            })
        );
    }

    #[test]
    fn python_list_strings() {
        assert_eq!(python_list("['a', 'b']"), vec!["a", "b"]);
        assert_eq!(python_list("primary"), vec!["primary"]);
        assert_eq!(python_list("[]"), Vec::<String>::new());
        assert_eq!(python_list("  "), Vec::<String>::new());
    }
}
