//! Requests: Poisson issue times and origin–destination pairs drawn from a
//! demand model.

use rand::Rng;
use rand_distr::{Distribution, Exp};

use super::{DemandModel, IssueTimes};

/// One passenger request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// Id, counting from 1 in issue order.
    pub id: u64,
    /// Issue time, seconds since the start of the run.
    pub issue_s: f64,
    /// Origin node.
    pub origin: u32,
    /// Destination node.
    pub destination: u32,
}

/// Draws the requests issued in `[0, horizon_s)`: Poisson issue times (by
/// thinning for a profile) and pairs from `model`.
pub fn generate_requests(
    model: &DemandModel,
    times: &IssueTimes,
    horizon_s: f64,
    rng: &mut impl Rng,
) -> Vec<Request> {
    let max_rate = times.max_rate();
    let mut requests = Vec::new();
    let Ok(gap) = Exp::new(max_rate) else {
        return requests;
    };
    let mut t = 0.0;
    loop {
        t += gap.sample(rng);
        if t >= horizon_s {
            break;
        }
        if let IssueTimes::Profile { .. } = times
            && rng.random::<f64>() * max_rate > times.rate_at(t)
        {
            continue;
        }
        let (origin, destination) = model.sample_pair(rng);
        requests.push(Request {
            id: requests.len() as u64 + 1,
            issue_s: t,
            origin,
            destination,
        });
    }
    requests
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demand::DemandError;
    use crate::regions::Partition;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn constant_rate_poisson_has_the_right_mean_count() -> Result<(), DemandError> {
        // Two regions of two nodes each, on a fake partition.
        let partition = Partition {
            region_of: vec![0, 0, 1, 1],
            centroids: vec![[0.0, 0.0], [1.0, 0.0]],
            wcss_km2: 0.0,
        };
        let model = DemandModel::generated(
            &partition,
            vec![1.0; 4],
            vec![1.0; 4],
            &[0.3, 0.7],
            &[0.6, 0.4],
        )?;
        let (po, pd) = model.shares();
        assert!((po[0] - 0.3).abs() < 1e-9 && (pd[0] - 0.6).abs() < 1e-9);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let times = IssueTimes::Constant { rate_per_s: 0.5 };
        let requests = generate_requests(&model, &times, 20_000.0, &mut rng);
        // Mean 10 000, sd 100.
        assert!(
            (requests.len() as f64 - 10_000.0).abs() < 500.0,
            "{}",
            requests.len()
        );
        assert!(requests.iter().all(|r| r.origin != r.destination));
        assert!(requests.windows(2).all(|w| w[0].issue_s < w[1].issue_s));
        let from_0 =
            requests.iter().filter(|r| r.origin < 2).count() as f64 / requests.len() as f64;
        assert!((from_0 - 0.3).abs() < 0.02, "{from_0}");
        Ok(())
    }
}
