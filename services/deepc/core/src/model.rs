//! The offline part: the model of the data, with the factor L of the
//! stacked Hankel matrix and everything of the QP that depends on the data
//! only (the diagonalized Hessian, the constraint matrix, the dual Hessian).

use clarabel::algebra::CscMatrix;
use nalgebra::{DMatrix, DVector};

use crate::hankel::{Blocks, hankel, ordered_cholesky};
use crate::{DeepcError, Dims, Sample, Weights};

/// The offline part: the factor L and the data-only Hessian.
#[derive(Debug, Clone)]
pub struct Model {
    /// The sizes.
    pub(crate) dims: Dims,
    /// The cost.
    pub(crate) weights: Weights,
    /// The row blocks of the Hankel matrix (and of L).
    pub(crate) blocks: Blocks,
    /// Rank of H: the coordinates of c.
    pub(crate) rank: usize,
    /// For each coordinate of c, the row that introduced it.
    pub(crate) pivots: Vec<usize>,
    /// Coordinates fixed by the known rows.
    pub(crate) known_rank: usize,
    /// The Hessian over the free coordinates is `V D Vᵀ`; in `z = Vᵀ c_f`
    /// it is diagonal: `D`.
    pub(crate) eigenvalues: DVector<f64>,
    /// V (free × free).
    pub(crate) basis: DMatrix<f64>,
    /// K, the constraint matrix in z (row sums of the first step, then
    /// −u_f, then −y_f); data-only.
    pub(crate) constraints: DMatrix<f64>,
    /// Upper triangle of the dual Hessian `K D⁻¹ Kᵀ` (CSC); data-only.
    pub(crate) dual_hessian: CscMatrix<f64>,
    /// The same dual Hessian, dense (for the active-set solver).
    pub(crate) dual_dense: DMatrix<f64>,
    /// `−I` on the inequality multipliers (they are ≥ 0), CSC.
    pub(crate) dual_bounds: CscMatrix<f64>,
    /// Blocks of L and data-only terms of the objective, for the online
    /// phases.
    pub(crate) online: crate::online_data::OnlineData,
    /// The composed maps of the fast path (`None`: it falls back to the
    /// Clarabel path).
    pub(crate) fast: Option<crate::fast_path::FastData>,
    /// Columns of the data's Hankel matrix.
    pub columns: usize,
}

impl Model {
    /// Builds the Hankel matrix of `data`, factorizes it and prepares the
    /// Hessian.
    pub fn new(data: &[Sample], dims: Dims, weights: Weights) -> Result<Self, DeepcError> {
        let r = dims.regions;
        if weights.q.len() != r || weights.r.len() != r * r {
            return Err(DeepcError::Shape(format!(
                "Q needs {r} entries and R needs {} entries",
                r * r
            )));
        }
        let h = hankel(data, dims)?;
        let blocks = Blocks::new(dims);
        let columns = h.ncols();
        let gram = &h * h.transpose();
        let rows = blocks.rows();
        let (l, pivots) = ordered_cholesky(&gram);
        let rank = pivots.len();
        // Compact to rows × rank.
        let mut compact = vec![0.0; rows * rank];
        for i in 0..rows {
            compact[i * rank..(i + 1) * rank].copy_from_slice(&l[i * rows..i * rows + rank]);
        }
        let known_rank = pivots.iter().filter(|&&p| p < blocks.known()).count();
        let free = rank - known_rank;
        // Hessian 2(λ_g I + λ_y A_pᵀ A_p) over the free coordinates.
        let mut hess = DMatrix::<f64>::identity(free, free) * (2.0 * weights.lambda_g);
        for row in blocks.yp.0..blocks.yp.1 {
            let a = &compact[row * rank + known_rank..(row + 1) * rank];
            for x in 0..free {
                if a[x] == 0.0 {
                    continue;
                }
                for z in x..free {
                    hess[(x, z)] += 2.0 * weights.lambda_y * a[x] * a[z];
                }
            }
        }
        // hess holds the upper triangle: mirror it, then diagonalize.
        for x in 0..free {
            for z in 0..x {
                hess[(x, z)] = hess[(z, x)];
            }
        }
        // (nalgebra cannot diagonalize an empty matrix: degenerate data.)
        let (basis, eigenvalues) = if free == 0 {
            (DMatrix::zeros(0, 0), DVector::zeros(0))
        } else {
            let eigen = hess.symmetric_eigen();
            (eigen.eigenvectors, eigen.eigenvalues)
        };
        // Constraint rows over c_f, then times V.
        let mut rows_cf = Vec::new();
        for i in 0..r {
            let mut coefs = vec![0.0; free];
            for j in 0..r {
                let row = blocks.uf.0 + i * r + j;
                for (c, a) in coefs
                    .iter_mut()
                    .zip(&compact[row * rank + known_rank..(row + 1) * rank])
                {
                    *c += a;
                }
            }
            rows_cf.push(coefs);
        }
        for row in (blocks.uf.0..blocks.uf.1).chain(blocks.yf.0..blocks.yf.1) {
            rows_cf.push(
                compact[row * rank + known_rank..(row + 1) * rank]
                    .iter()
                    .map(|a| -a)
                    .collect(),
            );
        }
        let a_cf = DMatrix::from_fn(rows_cf.len(), free, |i, j| rows_cf[i][j]);
        let constraints = &a_cf * &basis;
        // The dual QP: its Hessian K D⁻¹ Kᵀ is small (constraints × constraints).
        let scaled = DMatrix::from_fn(constraints.nrows(), free, |i, j| {
            constraints[(i, j)] / eigenvalues[j]
        });
        let dual_dense = &scaled * constraints.transpose();
        let dual_hessian = upper_csc(&dual_dense);
        let n_c = constraints.nrows();
        let inequalities = n_c - r;
        let dual_bounds = CscMatrix::new_from_triplets(
            inequalities,
            n_c,
            (0..inequalities).collect(),
            (r..n_c).collect(),
            vec![-1.0; inequalities],
        );
        let online = crate::online_data::OnlineData::new(
            &compact, rank, &pivots, known_rank, &blocks, dims, &weights,
        );
        let fast = crate::fast_path::FastData::new(
            &online,
            &constraints,
            &basis,
            &eigenvalues,
            weights.lambda_y,
            r,
        );
        Ok(Self {
            fast,
            online,
            dims,
            weights,
            blocks,
            rank,
            pivots,
            known_rank,
            eigenvalues,
            basis,
            constraints,
            dual_hessian,
            dual_dense,
            dual_bounds,
            columns,
        })
    }

    /// The sizes.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// The cost.
    pub fn weights(&self) -> &Weights {
        &self.weights
    }

    /// Rank of the stacked Hankel matrix.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Free coordinates of the online QP.
    pub fn free(&self) -> usize {
        self.rank - self.known_rank
    }
}

/// The upper triangle of a dense symmetric matrix, as CSC.
fn upper_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    let n = m.nrows();
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..=j {
            let v = m[(i, j)];
            if v != 0.0 {
                rows.push(i);
                cols.push(j);
                vals.push(v);
            }
        }
    }
    CscMatrix::new_from_triplets(n, n, rows, cols, vals)
}
