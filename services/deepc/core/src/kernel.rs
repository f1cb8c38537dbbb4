//! The dense kernels of the fast online path: dot products, `y += a x`,
//! row-major matrix–vector products and a forward substitution.
//!
//! Each kernel is compiled for several instruction sets (AVX-512, AVX2,
//! the baseline) and the best one the processor has is picked at run time
//! (`multiversion`), so one binary runs everywhere at the speed of the
//! machine. The result does not depend on which one runs: a dot product
//! always sums over the same eight lanes in the same order, and Rust never
//! fuses a multiplication and an addition into one rounding, so every
//! machine computes the same bits and a run stays reproducible by seed.

use multiversion::multiversion;

/// Lanes of a dot product: its summation order, fixed on every machine.
const LANES: usize = 8;

/// `aᵀb` over the shorter of the two.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma", "aarch64+neon"))]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (chunks_a, chunks_b) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f64 = chunks_a
        .remainder()
        .iter()
        .zip(chunks_b.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut lanes = [0.0f64; LANES];
    for (x, y) in chunks_a.zip(chunks_b) {
        for k in 0..LANES {
            lanes[k] += x[k] * y[k];
        }
    }
    lanes.iter().sum::<f64>() + tail
}

/// `y += alpha · x` over the shorter of the two.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma", "aarch64+neon"))]
pub(crate) fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// A dense matrix stored row after row, so that each entry of a product is
/// one contiguous dot product.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct RowMajor {
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// `rows × cols` entries, row after row.
    data: Vec<f64>,
}

impl RowMajor {
    /// The matrix whose entry `(i, j)` is `f(i, j)`.
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Self { rows, cols, data }
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// `out = self · x` (`x` has `cols` entries, `out` has `rows`).
    pub fn mul_into(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(self.rows) {
            *o = dot(self.row(i), x);
        }
    }

    /// `self · x` as a new vector.
    pub fn mul(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.rows];
        self.mul_into(x, &mut out);
        out
    }
}

/// A lower-triangular matrix stored row after row without its zeros (row
/// `i` holds `i + 1` entries, the diagonal last).
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct PackedLower {
    /// Rows (and columns).
    pub size: usize,
    /// The entries, `size (size + 1) / 2` of them.
    data: Vec<f64>,
}

impl PackedLower {
    /// The lower triangle of the matrix whose entry `(i, j)` is `f(i, j)`.
    pub fn from_fn(size: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(size * (size + 1) / 2);
        for i in 0..size {
            for j in 0..=i {
                data.push(f(i, j));
            }
        }
        Self { size, data }
    }

    /// The solution `x` of `L x = b` by forward substitution; `None` when
    /// a diagonal entry is 0 or `b` has another size.
    pub fn solve(&self, b: &[f64]) -> Option<Vec<f64>> {
        if b.len() != self.size {
            return None;
        }
        let mut x = vec![0.0; self.size];
        let mut start = 0;
        for i in 0..self.size {
            let row = &self.data[start..start + i + 1];
            let diagonal = row[i];
            if diagonal == 0.0 {
                return None;
            }
            x[i] = (b[i] - dot(&row[..i], &x[..i])) / diagonal;
            start += i + 1;
        }
        Some(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kernels_match_the_textbook_formulas() {
        let a: Vec<f64> = (0..21).map(|i| i as f64 * 0.5 - 3.0).collect();
        let b: Vec<f64> = (0..21).map(|i| (i * i) as f64 * 0.1).collect();
        let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert!((dot(&a, &b) - plain).abs() <= 1e-12 * plain.abs());
        let mut y = b.clone();
        axpy(2.0, &a, &mut y);
        assert!(
            y.iter()
                .zip(&a)
                .zip(&b)
                .all(|((y, a), b)| *y == b + 2.0 * a)
        );

        let m = RowMajor::from_fn(3, 21, |i, j| a[j] * (i + 1) as f64);
        let product = m.mul(&b);
        for (i, p) in product.iter().enumerate() {
            assert!((p - plain * (i + 1) as f64).abs() <= 1e-9);
        }

        // L = [[2, 0, 0], [1, 4, 0], [−1, 2, 5]], x = (1, 2, 3).
        let entries = [[2.0, 0.0, 0.0], [1.0, 4.0, 0.0], [-1.0, 2.0, 5.0]];
        let l = PackedLower::from_fn(3, |i, j| entries[i][j]);
        let x = l.solve(&[2.0, 9.0, 18.0]).expect("a regular system");
        assert_eq!(x, vec![1.0, 2.0, 3.0]);
        assert_eq!(PackedLower::from_fn(1, |_, _| 0.0).solve(&[1.0]), None);
        assert_eq!(l.solve(&[1.0]), None);
    }
}
