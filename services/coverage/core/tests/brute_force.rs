//! Coverage against brute force on small random strongly connected graphs:
//! every covered node belongs to its nearest vehicle (Floyd–Warshall times),
//! nothing beyond r is covered, and each target is a true weighted 1-median
//! of its cell.

use amod_city::geo::LonLat;
use amod_city::graphml::{RawEdge, RawGraph, RawNode};
use amod_city::{AllPairs, Network, SpeedModel};
use amod_coverage_core::{Coverage, Generator, UNOWNED, targets};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_network(rng: &mut ChaCha8Rng, n: usize) -> Network {
    let nodes = (0..n)
        .map(|i| RawNode {
            osm_id: i as u64 + 1,
            pos: LonLat {
                lon: 114.0 + rng.random::<f64>() * 0.02,
                lat: 22.5 + rng.random::<f64>() * 0.02,
            },
        })
        .collect();
    let mut edges: Vec<RawEdge> = (0..n)
        .map(|i| RawEdge {
            from: i,
            to: (i + 1) % n,
            length_m: rng.random_range(50.0..400.0),
            highway: vec![],
            travel_time_s: None,
        })
        .collect();
    for _ in 0..2 * n {
        edges.push(RawEdge {
            from: rng.random_range(0..n),
            to: rng.random_range(0..n),
            length_m: rng.random_range(50.0..400.0),
            highway: vec![],
            travel_time_s: None,
        });
    }
    match Network::from_raw(&RawGraph { nodes, edges }, &SpeedModel::uniform(36.0)) {
        Ok((net, _)) => net,
        Err(e) => panic!("{e}"),
    }
}

fn floyd_warshall(net: &Network) -> Vec<Vec<f64>> {
    let n = net.node_count();
    let mut d = vec![vec![f64::INFINITY; n]; n];
    for (i, row) in d.iter_mut().enumerate() {
        row[i] = 0.0;
    }
    for e in net.edges() {
        let cell = &mut d[e.from as usize][e.to as usize];
        *cell = cell.min(e.time_s);
    }
    for k in 0..n {
        for i in 0..n {
            for j in 0..n {
                let via = d[i][k] + d[k][j];
                if via < d[i][j] {
                    d[i][j] = via;
                }
            }
        }
    }
    d
}

#[test]
fn partition_and_centroids_match_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    for case in 0..60 {
        let n = rng.random_range(8..40);
        let net = random_network(&mut rng, n);
        let n = net.node_count();
        let d = floyd_warshall(&net);
        let paths = AllPairs::compute(&net);
        // A region: a random subset of the nodes.
        let region: Vec<u32> = (0..n as u32).filter(|_| rng.random_bool(0.6)).collect();
        if region.is_empty() {
            continue;
        }
        let count = rng.random_range(1..=region.len().min(6));
        let generators: Vec<Generator> = (0..count)
            .map(|k| Generator {
                vehicle: 100 + k as u32,
                node: region[rng.random_range(0..region.len())],
            })
            .collect();
        let density: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
        let r = rng.random_range(20.0..200.0);
        let mut coverage = Coverage::new(n);
        let partition = coverage.partition(&net, &generators, &region, r);
        for (k, &q) in region.iter().enumerate() {
            let nearest = generators
                .iter()
                .map(|g| d[g.node as usize][q as usize])
                .fold(f64::INFINITY, f64::min);
            let owner = partition.owner[k];
            if nearest > r + 1e-9 {
                assert_eq!(owner, UNOWNED, "case {case}: node {q} beyond r is covered");
                continue;
            }
            assert_ne!(
                owner, UNOWNED,
                "case {case}: node {q} within r is not covered"
            );
            let owner_time = d[generators[owner as usize].node as usize][q as usize];
            assert!(
                (owner_time - nearest).abs() < 1e-6,
                "case {case}: node {q} not given to its nearest vehicle"
            );
            assert!((partition.time_s[k] - nearest).abs() < 1e-6);
            // Ties go to the generator listed first.
            let first = generators
                .iter()
                .position(|g| (d[g.node as usize][q as usize] - nearest).abs() < 1e-9)
                .unwrap_or(usize::MAX);
            assert_eq!(
                owner as usize, first,
                "case {case}: tie not broken by order"
            );
        }
        // Centroids: the chosen node of each cell has the least weighted cost.
        let chosen = targets(
            &mut coverage,
            &net,
            &paths,
            &density,
            &generators,
            &region,
            r,
        );
        for (g, (generator, target)) in generators.iter().zip(&chosen).enumerate() {
            assert_eq!(generator.vehicle, target.vehicle);
            let cell: Vec<u32> = region
                .iter()
                .zip(&partition.owner)
                .filter(|&(_, &o)| o == g as u32)
                .map(|(&q, _)| q)
                .collect();
            if cell.is_empty() {
                assert_eq!(target.node, generator.node, "an empty cell stays");
                continue;
            }
            assert!(
                cell.contains(&target.node),
                "case {case}: target outside the cell"
            );
            let cost = |c: u32| {
                cell.iter()
                    .map(|&q| density[q as usize] * d[c as usize][q as usize])
                    .sum::<f64>()
            };
            let best = cell.iter().map(|&c| cost(c)).fold(f64::INFINITY, f64::min);
            assert!(
                cost(target.node) <= best * (1.0 + 1e-5) + 1e-6,
                "case {case}: {} > {best}",
                cost(target.node)
            );
        }
    }
}

#[test]
fn a_lone_vehicle_with_unbounded_radius_covers_everything_it_reaches() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let net = random_network(&mut rng, 30);
    let region: Vec<u32> = (0..net.node_count() as u32).collect();
    let mut coverage = Coverage::new(net.node_count());
    let p = coverage.partition(
        &net,
        &[Generator {
            vehicle: 1,
            node: 0,
        }],
        &region,
        f64::INFINITY,
    );
    assert!(p.owner.iter().all(|&o| o == 0));
    // Reusing the buffers gives the same answer.
    let again = coverage.partition(
        &net,
        &[Generator {
            vehicle: 1,
            node: 0,
        }],
        &region,
        f64::INFINITY,
    );
    assert_eq!(p, again);
}
