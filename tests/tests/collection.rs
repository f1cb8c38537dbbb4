//! Data collection over Zenoh on the built-in city: the recorded `u` are the
//! random ratios times the empty vehicles (row sums = e), `Σ w^O = Σ w^D`,
//! the run is reproducible, and a DeePC model builds from the data.

use std::sync::Arc;

use amod_bus::Shutdown;
use amod_city::{City, Scenario};
use amod_deepc_core::{Dims, Model, Weights};
use amod_tests::workspace_file;

async fn collect(steps: usize, seed: u64) -> amod_deepc::data::CollectedData {
    let mut scenario =
        Scenario::read(&workspace_file("scenarios/builtin.toml")).unwrap_or_else(|e| panic!("{e}"));
    sim_driver::collect::frame(&mut scenario, steps);
    let city = match City::load(&scenario, None) {
        Ok(c) => Arc::new(c),
        Err(e) => panic!("{e}"),
    };
    let (_trigger, shutdown) = Shutdown::new();
    match sim_driver::collect::collect(city, seed, steps, shutdown, &mut |_, _| {}).await {
        Ok(data) => data,
        Err(e) => panic!("{e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn collected_data_means_what_the_controller_will_use() {
    let data = collect(40, 5).await;
    assert_eq!(data.steps.len(), 40);
    assert_eq!(data.regions, 5);
    let mut moved = 0.0;
    for s in &data.steps {
        for i in 0..5 {
            let row: f64 = s.u[i * 5..(i + 1) * 5].iter().sum();
            assert!(
                (row - s.e[i]).abs() < 1e-9,
                "step {}: row {i} sums to {row}, e = {}",
                s.step,
                s.e[i]
            );
            moved += s.u[i * 5..(i + 1) * 5]
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(_, x)| x)
                .sum::<f64>();
        }
        let (o, d): (f64, f64) = (s.w_o.iter().sum(), s.w_d.iter().sum());
        assert_eq!(o, d, "step {}: Σ w^O ≠ Σ w^D", s.step);
        assert!(s.y.iter().zip(&s.w_o).all(|(y, w)| *y >= 0.0 && *w >= 0.0));
    }
    assert!(moved > 0.0, "the random ratios moved nobody");
    // Steps are consecutive.
    assert!(data.steps.windows(2).all(|w| w[1].step == w[0].step + 1));
    // Reproducible.
    assert_eq!(collect(40, 5).await, data);
    // A small DeePC model builds from it.
    let dims = Dims {
        regions: 5,
        t_ini: 4,
        horizon: 2,
    };
    let weights = Weights {
        alpha: 150.0,
        q: vec![0.06, 0.35, 0.22, 0.29, 0.08],
        r: vec![1.0; 25],
        lambda_g: 1000.0,
        lambda_y: 0.01,
    };
    let model = Model::new(&data.samples(), dims, weights).unwrap_or_else(|e| panic!("{e}"));
    assert!(model.rank() > 0);
}
