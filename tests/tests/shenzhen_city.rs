//! The city model on the real Shenzhen data (skipped without `AMOD_DATA_DIR`):
//! the Futian network, its regions and demand, and the all-pairs paths against
//! petgraph's own Dijkstra.

use std::collections::BTreeMap;

use amod_city::graphml;
use amod_city::regions;
use amod_city::{City, Scenario};
use amod_tests::{data_dir, workspace_file};
use petgraph::algo::{dijkstra, kosaraju_scc};
use petgraph::graph::{DiGraph, NodeIndex};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn futian(test: &str) -> Option<City> {
    city("scenarios/shenzhen-futian.toml", test)
}

fn city(file: &str, test: &str) -> Option<City> {
    let dir = data_dir(test)?;
    let scenario = Scenario::read(&workspace_file(file)).unwrap_or_else(|e| panic!("{e}"));
    match City::load(&scenario, Some(&dir)) {
        Ok(city) => Some(city),
        Err(e) => panic!("{e}"),
    }
}

/// The demand model has the paper's regional shares (within 0.005) and the
/// window's requests the paper's offered load (0.8 ± 0.03).
fn has_the_paper_shares_and_load(city: &City) {
    let (phi_o, phi_d) = city.demand.shares();
    for (got, want) in phi_o.iter().chain(&phi_d).zip(
        amod_city::scenario::PAPER_PHI_O
            .iter()
            .chain(&amod_city::scenario::PAPER_PHI_D),
    ) {
        assert!((got - want).abs() < 0.005, "{phi_o:?} {phi_d:?}");
    }
    let requests = city.requests(1);
    let load = city.offered_load(&requests, city.scenario.fleet.vehicles);
    assert!((load - 0.8).abs() < 0.03, "offered load {load}");
}

#[test]
fn futian_city_matches_the_data_and_the_paper_shares() {
    let Some(city) = futian("futian_city_matches_the_data_and_the_paper_shares") else {
        return;
    };
    // The data README: the largest strongly connected component has ≈1830 nodes.
    assert_eq!(city.network.node_count(), 1830);
    let mut graph: DiGraph<(), ()> = DiGraph::new();
    let nodes: Vec<NodeIndex> = (0..city.network.node_count())
        .map(|_| graph.add_node(()))
        .collect();
    for e in city.network.edges() {
        graph.add_edge(nodes[e.from as usize], nodes[e.to as usize], ());
    }
    assert_eq!(
        kosaraju_scc(&graph).len(),
        1,
        "kept network is not strongly connected"
    );

    for (region, members) in city.partition.members().iter().enumerate() {
        assert!(
            members.len() >= 100,
            "region {region} has {} nodes",
            members.len()
        );
    }
    let od = city.od.as_ref().map_or(0.0, |od| od.trips_kept);
    assert!(od > 20_000.0, "{od} OD trips kept");
    has_the_paper_shares_and_load(&city);
}

/// The paper's own network: its counts, and regions numbered as the
/// paper's (the order whose L^IJ matches the paper's best is the one the
/// scenario sets), each with the paper's shares.
#[test]
fn the_paper_network_has_the_papers_counts_and_numbering() {
    let test = "the_paper_network_has_the_papers_counts_and_numbering";
    let Some(city) = city("scenarios/shenzhen-paper.toml", test) else {
        return;
    };
    assert_eq!(city.network.node_count(), 1858);
    assert_eq!(city.network.edge_count(), 2 * 2013);
    let Some(order) = city.scenario.regions.order.clone() else {
        panic!("the paper scenario numbers its regions");
    };
    // In the numbering in use the best match is the identity: the scenario's
    // order is the best one.
    let Some(best) = regions::best_match(&city.transfer_km, &regions::PAPER_L_KM) else {
        panic!("five regions");
    };
    assert_eq!(best.order, vec![0, 1, 2, 3, 4], "scenario order {order:?}");
    assert!(best.correlation > 0.95, "{best:?}");
    has_the_paper_shares_and_load(&city);
    // Demand on the streets: every node that receives weight lies in its
    // end's cell (or is a cell's fallback), and nearly every node is an origin.
    let Some(spread) = &city.spread_od else {
        panic!("the paper scenario spreads its OD ends");
    };
    let step = city.scenario.demand.od_cell_deg;
    for cell in &spread.cells {
        for &v in &cell.nodes {
            let pos = city.network.nodes()[v as usize].pos;
            assert!(
                cell.fallback
                    || ((pos.lon - cell.centre[0]).abs() <= step[0] / 2.0 + 1e-12
                        && (pos.lat - cell.centre[1]).abs() <= step[1] / 2.0 + 1e-12),
                "{cell:?}"
            );
        }
    }
    let origins = city
        .demand
        .origin_probability()
        .iter()
        .filter(|&&p| p > 0.0)
        .count();
    assert!(origins >= 1700, "{origins} origin nodes");
}

#[test]
fn all_pairs_agree_with_petgraph_dijkstra_on_random_sources() {
    let Some(city) = futian("all_pairs_agree_with_petgraph_dijkstra_on_random_sources") else {
        return;
    };
    let network = &city.network;
    let mut graph: DiGraph<(), f64> = DiGraph::new();
    let nodes: Vec<NodeIndex> = (0..network.node_count())
        .map(|_| graph.add_node(()))
        .collect();
    for e in network.edges() {
        graph.add_edge(nodes[e.from as usize], nodes[e.to as usize], e.time_s);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..100 {
        let source = rng.random_range(0..network.node_count());
        let reference = dijkstra(&graph, nodes[source], None, |e| *e.weight());
        assert_eq!(reference.len(), network.node_count());
        for (target, &time) in &reference {
            let got = city.paths.time_s(source as u32, target.index() as u32) as f64;
            assert!(
                (got - time).abs() <= 1e-4 * time.max(1.0),
                "{source} -> {}: {got} vs {time}",
                target.index()
            );
        }
    }
}

#[test]
fn real_graphml_quirks_are_handled() {
    let Some(dir) = data_dir("real_graphml_quirks_are_handled") else {
        return;
    };
    let path = dir.join("shenzhen/futian_drive.graphml");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => panic!("{}: {e}", path.display()),
    };
    let raw = graphml::parse(&text).unwrap_or_else(|e| panic!("{e}"));
    // The data README: 1970 nodes, 3908 directed edges.
    assert_eq!(raw.nodes.len(), 1970);
    assert_eq!(raw.edges.len(), 3908);
    // OSMnx's Python-list strings were split.
    assert!(raw.edges.iter().any(|e| e.highway.len() > 1));
    assert!(
        raw.edges
            .iter()
            .all(|e| e.highway.iter().all(|h| !h.contains('[')))
    );
    // Parallel edges: the kept one is the shortest of its pair.
    let mut shortest: BTreeMap<(u64, u64), f64> = BTreeMap::new();
    for e in &raw.edges {
        let key = (raw.nodes[e.from].osm_id, raw.nodes[e.to].osm_id);
        let s = shortest.entry(key).or_insert(f64::INFINITY);
        *s = s.min(e.length_m);
    }
    let (network, stats) =
        amod_city::Network::from_raw(&raw, &amod_city::SpeedModel::uniform(17.0))
            .unwrap_or_else(|e| panic!("{e}"));
    assert!(stats.parallel_edges_dropped > 0);
    for e in network.edges() {
        let key = (network.node(e.from).osm_id, network.node(e.to).osm_id);
        assert_eq!(Some(&e.length_m), shortest.get(&key));
    }
}

#[test]
fn kmeans_on_the_real_network_is_deterministic() {
    let Some(city) = futian("kmeans_on_the_real_network_is_deterministic") else {
        return;
    };
    let again = regions::partition(&city.network, 5, city.scenario.regions.seed)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again, city.partition);
    let lons: Vec<f64> = city
        .partition
        .centroids
        .iter()
        .map(|c| city.network.projection().unproject(*c).lon)
        .collect();
    assert!(lons.windows(2).all(|w| w[0] < w[1]), "{lons:?}");
}
