//! The demand forecast the fleet publishes as the oracle forecaster: the
//! true future counts of its own request stream, with or without noise.

use amod_proto::v1;
use amod_sim_core::Simulator;

use crate::Forecast;

/// The forecast of `mode` for upper steps `first..first + N`; the noise of
/// a noisy forecast is drawn from `seed` (redrawn at every step).
pub fn forecast(sim: &Simulator, mode: Forecast, first: u64, seed: u64) -> v1::DemandForecast {
    match mode {
        Forecast::Oracle => oracle_forecast(sim, first),
        Forecast::Noisy { snr_db } => noisy_forecast(sim, first, snr_db, seed),
    }
}

/// The true request counts of upper steps `first..first + N` by origin and
/// destination region (step k covers `[(k − 1)·T_u, k·T_u)`).
pub fn oracle_forecast(sim: &Simulator, first: u64) -> v1::DemandForecast {
    let n = sim.city().scenario.upper.horizon;
    forecast_from_cells(sim, first, &od_cells(sim, first, n))
}

/// A forecast from `N × R × R` origin–destination cells: `w^O` their row
/// sums, `w^D` their column sums (so both count the same requests).
fn forecast_from_cells(sim: &Simulator, first: u64, cells: &[f64]) -> v1::DemandForecast {
    let r = sim.city().partition.count();
    let n = cells.len() / (r * r);
    let mut from = vec![0.0; n * r];
    let mut to = vec![0.0; n * r];
    for (k, &x) in cells.iter().enumerate() {
        let (i, o, d) = (k / (r * r), (k / r) % r, k % r);
        from[i * r + o] += x;
        to[i * r + d] += x;
    }
    v1::DemandForecast {
        step: first,
        regions: r as u32,
        horizon: n as u32,
        requests_from: from,
        requests_to: to,
        // Of no run yet: the fleet's bus stamps the run's epoch.
        epoch: 0,
    }
}

/// The true requests of steps `first..first + N` by (origin, destination)
/// region cell: `N × R × R`.
fn od_cells(sim: &Simulator, first: u64, steps: usize) -> Vec<f64> {
    let city = sim.city();
    let r = city.partition.count();
    let step_s = city.scenario.upper.step_s;
    let start = (first.max(1) - 1) as f64 * step_s;
    let mut cells = vec![0.0; steps * r * r];
    let requests = sim.requests();
    let begin = requests.partition_point(|q| q.issue_s < start);
    for q in &requests[begin..] {
        let i = ((q.issue_s - start) / step_s) as usize;
        if i >= steps {
            break;
        }
        let o = city.partition.region_of[q.origin as usize] as usize;
        let d = city.partition.region_of[q.destination as usize] as usize;
        cells[i * r * r + o * r + d] += 1.0;
    }
    cells
}

/// The oracle forecast with Gaussian noise on each OD cell (see
/// [`Forecast::Noisy`]): as the paper defines the SNR,
/// `SNR = 10 log10(Σ_IJ var(w̃^IJ) / σ²)`, σ² is the sum over the R × R OD
/// cells of each cell's variance over the evaluation window's steps,
/// divided by `10^(SNR/10)`.
pub fn noisy_forecast(sim: &Simulator, first: u64, snr_db: f64, seed: u64) -> v1::DemandForecast {
    use rand_distr::{Distribution, Normal};
    let city = sim.city();
    let r = city.partition.count();
    let n = city.scenario.upper.horizon;
    let step_s = city.scenario.upper.step_s;
    let (w0, w1) = city.scenario.window();
    let first_window = (w0 / step_s).round() as u64 + 1;
    let window_steps = ((w1 - w0) / step_s).round().max(1.0) as usize;
    let history = od_cells(sim, first_window, window_steps);
    let cells = r * r;
    let mut variance_sum = 0.0;
    for c in 0..cells {
        let values: Vec<f64> = (0..window_steps).map(|k| history[k * cells + c]).collect();
        let mean = values.iter().sum::<f64>() / window_steps as f64;
        variance_sum +=
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / window_steps as f64;
    }
    let sigma = (variance_sum / 10f64.powf(snr_db / 10.0)).sqrt();
    let mut rng = amod_city::rng::stream(seed, &format!("forecast-noise/{first}"));
    let mut cells = od_cells(sim, first, n);
    if let Ok(noise) = Normal::new(0.0, sigma.max(0.0)) {
        for x in &mut cells {
            *x = (*x + noise.sample(&mut rng)).max(0.0);
        }
    }
    forecast_from_cells(sim, first, &cells)
}
