//! Iterative proportional fitting: the calibration of a seed matrix to
//! regional origin and destination shares.

use super::DemandError;

/// The outcome of [`ipf`].
#[derive(Debug, Clone, PartialEq)]
pub struct IpfResult {
    /// Factor of every row.
    pub row_factors: Vec<f64>,
    /// Factor of every column.
    pub col_factors: Vec<f64>,
    /// Iterations performed (one row pass and one column pass each).
    pub iterations: usize,
    /// Largest absolute difference between an achieved and a target share.
    pub residual: f64,
}

/// Finds row and column factors `a_I`, `b_J` so that the matrix
/// `a_I · seed_IJ · b_J`, normalized to sum 1, has row sums `row_shares` and
/// column sums `col_shares` (each a probability vector). Stops when the
/// residual is below `tolerance` or after `max_iterations`.
pub fn ipf(
    seed: &[Vec<f64>],
    row_shares: &[f64],
    col_shares: &[f64],
    tolerance: f64,
    max_iterations: usize,
) -> Result<IpfResult, DemandError> {
    let r = row_shares.len();
    let c = col_shares.len();
    if seed.len() != r || seed.iter().any(|row| row.len() != c) {
        return Err(DemandError::Calibration(format!(
            "seed matrix is not {r} × {c}"
        )));
    }
    for (i, row) in seed.iter().enumerate() {
        if row_shares[i] > 0.0 && row.iter().sum::<f64>() <= 0.0 {
            return Err(DemandError::Calibration(format!(
                "region {i} has no trip starting in it, but its origin share is {}",
                row_shares[i]
            )));
        }
    }
    for j in 0..c {
        if col_shares[j] > 0.0 && seed.iter().map(|row| row[j]).sum::<f64>() <= 0.0 {
            return Err(DemandError::Calibration(format!(
                "region {j} has no trip ending in it, but its destination share is {}",
                col_shares[j]
            )));
        }
    }
    let mut a = vec![1.0; r];
    let mut b = vec![1.0; c];
    let total: f64 = seed.iter().flatten().sum();
    let scale = if total > 0.0 { 1.0 / total } else { 1.0 };
    let residual = |a: &[f64], b: &[f64]| {
        let mut worst: f64 = 0.0;
        for i in 0..r {
            let s: f64 = (0..c).map(|j| a[i] * seed[i][j] * b[j] * scale).sum();
            worst = worst.max((s - row_shares[i]).abs());
        }
        for j in 0..c {
            let s: f64 = (0..r).map(|i| a[i] * seed[i][j] * b[j] * scale).sum();
            worst = worst.max((s - col_shares[j]).abs());
        }
        worst
    };
    let mut iterations = 0;
    let mut res = residual(&a, &b);
    while res > tolerance && iterations < max_iterations {
        for i in 0..r {
            let s: f64 = (0..c).map(|j| seed[i][j] * b[j] * scale).sum();
            a[i] = if s > 0.0 { row_shares[i] / s } else { 0.0 };
        }
        for j in 0..c {
            let s: f64 = (0..r).map(|i| a[i] * seed[i][j] * scale).sum();
            b[j] = if s > 0.0 { col_shares[j] / s } else { 0.0 };
        }
        iterations += 1;
        res = residual(&a, &b);
    }
    Ok(IpfResult {
        row_factors: a.iter().map(|x| x * scale).collect(),
        col_factors: b,
        iterations,
        residual: res,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ipf_converges_to_the_target_shares() -> Result<(), DemandError> {
        let seed = vec![
            vec![5.0, 1.0, 2.0],
            vec![1.0, 9.0, 0.5],
            vec![3.0, 0.2, 4.0],
        ];
        let (po, pd) = ([0.2, 0.5, 0.3], [0.4, 0.25, 0.35]);
        let fit = ipf(&seed, &po, &pd, 1e-12, 10_000)?;
        assert!(fit.residual < 1e-12, "residual {}", fit.residual);
        for i in 0..3 {
            let row: f64 = (0..3)
                .map(|j| fit.row_factors[i] * seed[i][j] * fit.col_factors[j])
                .sum();
            let col: f64 = (0..3)
                .map(|k| fit.row_factors[k] * seed[k][i] * fit.col_factors[i])
                .sum();
            assert!((row - po[i]).abs() < 1e-12);
            assert!((col - pd[i]).abs() < 1e-12);
        }
        // Cross-ratios (the pattern inside) are preserved.
        let cross = |m: &dyn Fn(usize, usize) -> f64| m(0, 0) * m(1, 1) / (m(0, 1) * m(1, 0));
        let fitted = |i: usize, j: usize| fit.row_factors[i] * seed[i][j] * fit.col_factors[j];
        assert!((cross(&|i, j| seed[i][j]) - cross(&fitted)).abs() < 1e-9);
        Ok(())
    }

    #[test]
    fn ipf_reports_impossible_targets() {
        let seed = vec![vec![0.0, 0.0], vec![1.0, 1.0]];
        assert!(matches!(
            ipf(&seed, &[0.5, 0.5], &[0.5, 0.5], 1e-9, 100),
            Err(DemandError::Calibration(_))
        ));
    }
}
