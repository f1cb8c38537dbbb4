//! The data side: the stacked Hankel matrix and its row blocks, the rank by
//! an ordered Cholesky factorization, and the input Hankel matrix of the
//! persistent-excitation check.

use nalgebra::DMatrix;

use crate::{DeepcError, Dims, Sample};

/// Row blocks of the stacked Hankel matrix, in order, each as the range
/// `(start, end)` of its rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Blocks {
    /// U_p: past transfers u.
    pub(crate) up: (usize, usize),
    /// W_p: past requests w̃.
    pub(crate) wp: (usize, usize),
    /// W_f: future requests w̃ (where the forecast goes).
    pub(crate) wf: (usize, usize),
    /// Y_p: past answered requests y.
    pub(crate) yp: (usize, usize),
    /// U_f: future transfers u.
    pub(crate) uf: (usize, usize),
    /// Y_f: future answered requests y.
    pub(crate) yf: (usize, usize),
}

impl Blocks {
    /// The blocks for the sizes `d`.
    pub(crate) fn new(d: Dims) -> Self {
        let (m, p, r) = (d.m(), d.p_w(), d.regions);
        let mut at = 0;
        let mut block = |len: usize| {
            let b = (at, at + len);
            at += len;
            b
        };
        Self {
            up: block(d.t_ini * m),
            wp: block(d.t_ini * p),
            wf: block(d.horizon * p),
            yp: block(d.t_ini * r),
            uf: block(d.horizon * m),
            yf: block(d.horizon * r),
        }
    }
    /// All rows.
    pub(crate) fn rows(&self) -> usize {
        self.yf.1
    }
    /// The rows known before a solve (`U_p, W_p, W_f`), which come first.
    pub(crate) fn known(&self) -> usize {
        self.wf.1
    }
}

/// The stacked Hankel matrix `[U_p; W_p; W_f; Y_p; U_f; Y_f]` of the data,
/// one column per window of `T_ini + N` consecutive steps.
pub fn hankel(data: &[Sample], d: Dims) -> Result<DMatrix<f64>, DeepcError> {
    let depth = d.t_ini + d.horizon;
    if data.len() < depth {
        return Err(DeepcError::Shape(format!(
            "{} steps of data, fewer than T_ini + N = {depth}",
            data.len()
        )));
    }
    for s in data {
        if s.u.len() != d.m()
            || s.w_o.len() != d.regions
            || s.w_d.len() != d.regions
            || s.y.len() != d.regions
        {
            return Err(DeepcError::Shape(
                "a sample does not have R × R transfers and R of w^O, w^D, y".into(),
            ));
        }
        if s.u
            .iter()
            .chain(&s.w_o)
            .chain(&s.w_d)
            .chain(&s.y)
            .any(|x| !x.is_finite())
        {
            return Err(DeepcError::NonFinite("the collected data"));
        }
    }
    let b = Blocks::new(d);
    let cols = data.len() - depth + 1;
    let mut h = DMatrix::zeros(b.rows(), cols);
    let w: Vec<Vec<f64>> = data.iter().map(Sample::w_reduced).collect();
    let us: Vec<&[f64]> = data.iter().map(|s| s.u.as_slice()).collect();
    let ws: Vec<&[f64]> = w.iter().map(Vec::as_slice).collect();
    let ys: Vec<&[f64]> = data.iter().map(|s| s.y.as_slice()).collect();
    for j in 0..cols {
        fill(&mut h, b.up.0, j, &us, 0, d.t_ini);
        fill(&mut h, b.wp.0, j, &ws, 0, d.t_ini);
        fill(&mut h, b.wf.0, j, &ws, d.t_ini, d.horizon);
        fill(&mut h, b.yp.0, j, &ys, 0, d.t_ini);
        fill(&mut h, b.uf.0, j, &us, d.t_ini, d.horizon);
        fill(&mut h, b.yf.0, j, &ys, d.t_ini, d.horizon);
    }
    Ok(h)
}

/// Writes `steps` consecutive samples of `series` from `j + from` into column
/// `j`, starting at row `row`.
fn fill(
    h: &mut DMatrix<f64>,
    mut row: usize,
    j: usize,
    series: &[&[f64]],
    from: usize,
    steps: usize,
) {
    for sample in &series[j + from..j + from + steps] {
        for &x in *sample {
            h[(row, j)] = x;
            row += 1;
        }
    }
}

/// Relative size below which a row adds no coordinate (exactly dependent).
pub const DEPENDENT_TOLERANCE: f64 = 1e-10;

/// Rank of a matrix, by the Cholesky factorization of its Gram matrix in
/// row order ([`DEPENDENT_TOLERANCE`]): the number of rows that are not
/// combinations of earlier ones.
pub fn rank(matrix: &DMatrix<f64>) -> usize {
    let gram = matrix * matrix.transpose();
    ordered_cholesky(&gram).1.len()
}

/// Cholesky of a positive semi-definite matrix in row order: returns the
/// row-major factor (`n × n`, only the first `pivots.len()` columns used)
/// and the rows that introduced a coordinate.
pub(crate) fn ordered_cholesky(gram: &DMatrix<f64>) -> (Vec<f64>, Vec<usize>) {
    let rows = gram.nrows();
    let scale = (0..rows)
        .map(|i| gram[(i, i)])
        .fold(0.0, f64::max)
        .max(1e-300);
    let mut l = vec![0.0; rows * rows];
    let mut pivots: Vec<usize> = Vec::new();
    for i in 0..rows {
        for (k, &p) in pivots.iter().enumerate() {
            let dot: f64 = (0..k).map(|t| l[i * rows + t] * l[p * rows + t]).sum();
            l[i * rows + k] = (gram[(i, p)] - dot) / l[p * rows + k];
        }
        let k = pivots.len();
        let residual = gram[(i, i)] - (0..k).map(|t| l[i * rows + t].powi(2)).sum::<f64>();
        if residual > DEPENDENT_TOLERANCE * scale {
            l[i * rows + k] = residual.sqrt();
            pivots.push(i);
        }
    }
    (l, pivots)
}

/// The Hankel matrix of `col(u, w̃)` of depth `depth` (rows: the depth's
/// steps, each `R² + 2R − 1` entries), for the persistent-excitation check.
pub fn input_hankel(data: &[Sample], regions: usize, depth: usize) -> Option<DMatrix<f64>> {
    let per_step = regions * regions + 2 * regions - 1;
    if data.len() < depth || depth == 0 {
        return None;
    }
    let cols = data.len() - depth + 1;
    let series: Vec<Vec<f64>> = data
        .iter()
        .map(|s| {
            let mut v = s.u.clone();
            v.extend(s.w_reduced());
            v
        })
        .collect();
    if series.iter().any(|v| v.len() != per_step) {
        return None;
    }
    let refs: Vec<&[f64]> = series.iter().map(Vec::as_slice).collect();
    let mut h = DMatrix::zeros(per_step * depth, cols);
    for j in 0..cols {
        fill(&mut h, 0, j, &refs, 0, depth);
    }
    Some(h)
}
