//! What the online phases multiply by: blocks of the factor L and the
//! objective's data-only parts, cut out once when the model is built, so
//! that a solve is a handful of matrix–vector products.

use nalgebra::{DMatrix, DVector};

use crate::hankel::Blocks;
use crate::{Dims, Weights};

/// Blocks of L (row-major `rows × rank`, `known_rank` coordinates fixed by
/// the known rows) and the objective's data-only terms.
#[derive(Debug, Clone)]
pub(crate) struct OnlineData {
    /// The rows of L that introduced the known coordinates, over those
    /// coordinates: lower triangular (`known_rank²`).
    pub pivot_rows: DMatrix<f64>,
    /// The other known rows (exactly dependent ones), over the known
    /// coordinates, and their row numbers (they must agree with the rest).
    pub dependent_rows: DMatrix<f64>,
    /// Row numbers of `dependent_rows`.
    pub dependent: Vec<usize>,
    /// `Y_p`'s rows over the known and over the free coordinates.
    pub past_y_known: DMatrix<f64>,
    /// See `past_y_known`.
    pub past_y_free: DMatrix<f64>,
    /// `U_f`'s then `Y_f`'s rows over the known coordinates.
    pub future_known: DMatrix<f64>,
    /// The same rows over the free coordinates.
    pub future_free: DMatrix<f64>,
    /// The linear cost of the future rows (R on u_f, −α Q on y_f) through
    /// the known coordinates: `future_knownᵀ · cost`.
    pub cost_known: DVector<f64>,
    /// The same through the free coordinates: `future_freeᵀ · cost`.
    pub cost_free: DVector<f64>,
}

impl OnlineData {
    /// Cuts the blocks out of `l` (row-major, `rows × rank`).
    pub fn new(
        l: &[f64],
        rank: usize,
        pivots: &[usize],
        known_rank: usize,
        blocks: &Blocks,
        dims: Dims,
        weights: &Weights,
    ) -> Self {
        let at = |i: usize, j: usize| l[i * rank + j];
        let sub = |rows: &[usize], cols: std::ops::Range<usize>| {
            DMatrix::from_fn(rows.len(), cols.len(), |a, b| at(rows[a], cols.start + b))
        };
        let known = 0..known_rank;
        let free = known_rank..rank;
        let pivot_list: Vec<usize> = pivots[..known_rank].to_vec();
        let dependent: Vec<usize> = (0..blocks.known())
            .filter(|i| !pivot_list.contains(i))
            .collect();
        let past_y: Vec<usize> = (blocks.yp.0..blocks.yp.1).collect();
        let future: Vec<usize> = (blocks.uf.0..blocks.yf.1).collect();
        let (m, r) = (dims.m(), dims.regions);
        let cost = DVector::from_fn(future.len(), |k, _| {
            let row = future[k];
            if row < blocks.uf.1 {
                weights.r[(row - blocks.uf.0) % m]
            } else {
                -weights.alpha * weights.q[(row - blocks.yf.0) % r]
            }
        });
        let future_known = sub(&future, known.clone());
        let future_free = sub(&future, free.clone());
        Self {
            pivot_rows: sub(&pivot_list, known.clone()),
            dependent_rows: sub(&dependent, known.clone()),
            dependent,
            past_y_known: sub(&past_y, known),
            past_y_free: sub(&past_y, free),
            cost_known: future_known.tr_mul(&cost),
            cost_free: future_free.tr_mul(&cost),
            future_known,
            future_free,
        }
    }
}
