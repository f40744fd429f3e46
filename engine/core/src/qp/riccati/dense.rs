//! Small dense kernels on column-major slices for the Riccati interior point (`qp::riccati`).
//!
//! The blocks of the OCP QP are small (nx = 10, nu = 9 for the mobile manipulator) and the solver runs
//! them thousands of times per second. nalgebra's dynamic `gemv` and its element iterators carry a
//! per-call and per-element overhead larger than the arithmetic at these sizes (docs/tuning.md), so
//! the hot loops use these plain slice kernels, written so that the compiler vectorises them. A matrix is
//! passed as its column-major data and its number of rows.

/// Dot product with four accumulators (the blocks are short; this lets the compiler vectorise).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += x * y;
    }
    s
}

/// y += alpha x
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// y += x
#[inline]
pub fn add(x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += xi;
    }
}

/// Largest absolute entry (0 for an empty slice; NaN entries are skipped, so callers that must see
/// NaN check finiteness separately).
#[inline]
pub fn amax(v: &[f64]) -> f64 {
    // four independent lanes: a single running max is a dependency chain through every entry
    let mut acc = [0.0f64; 4];
    let mut chunks = v.chunks_exact(4);
    for c in &mut chunks {
        for i in 0..4 {
            let a = c[i].abs();
            if a > acc[i] {
                acc[i] = a;
            }
        }
    }
    for &x in chunks.remainder() {
        let a = x.abs();
        if a > acc[0] {
            acc[0] = a;
        }
    }
    acc[0].max(acc[1]).max(acc[2].max(acc[3]))
}

/// out += alpha A x, A column-major with leading dimension `ld` (column j is a[j * ld..j * ld + rows]),
/// x.len() columns; four columns per pass over out (one load and store of out per four columns).
#[inline]
pub fn gemv(alpha: f64, a: &[f64], ld: usize, rows: usize, x: &[f64], out: &mut [f64]) {
    let out = &mut out[..rows];
    let cols = x.len();
    let col = |j: usize| &a[j * ld..j * ld + rows];
    let mut j = 0;
    while j + 4 <= cols {
        let (c0, c1, c2, c3) = (col(j), col(j + 1), col(j + 2), col(j + 3));
        let (x0, x1, x2, x3) = (
            alpha * x[j],
            alpha * x[j + 1],
            alpha * x[j + 2],
            alpha * x[j + 3],
        );
        for i in 0..rows {
            out[i] += x0 * c0[i] + x1 * c1[i] + x2 * c2[i] + x3 * c3[i];
        }
        j += 4;
    }
    for (jj, &xj) in x.iter().enumerate().skip(j) {
        axpy(alpha * xj, col(jj), out);
    }
}

/// out[j] += alpha A[:, j]^T x for j < out.len(), A column-major with leading dimension `ld` and
/// x.len() rows; four columns per pass over x.
#[inline]
pub fn gemv_t(alpha: f64, a: &[f64], ld: usize, x: &[f64], out: &mut [f64]) {
    let rows = x.len();
    let cols = out.len();
    let col = |j: usize| &a[j * ld..j * ld + rows];
    let mut j = 0;
    while j + 4 <= cols {
        let (c0, c1, c2, c3) = (col(j), col(j + 1), col(j + 2), col(j + 3));
        let mut s = [0.0f64; 4];
        for i in 0..rows {
            let xi = x[i];
            s[0] += c0[i] * xi;
            s[1] += c1[i] * xi;
            s[2] += c2[i] * xi;
            s[3] += c3[i] * xi;
        }
        for (o, si) in out[j..j + 4].iter_mut().zip(s) {
            *o += alpha * si;
        }
        j += 4;
    }
    for (jj, o) in out.iter_mut().enumerate().skip(j) {
        *o += alpha * dot(col(jj), x);
    }
}

/// out += M x, M column-major with `rows` rows and x.len() columns.
#[inline]
pub fn mv_add(m: &[f64], rows: usize, x: &[f64], out: &mut [f64]) {
    gemv(1.0, m, rows, rows, x, out);
}

/// out += alpha M^T x, M column-major with `rows` = x.len() rows and out.len() columns.
#[inline]
pub fn mtv_add(alpha: f64, m: &[f64], x: &[f64], out: &mut [f64]) {
    if x.is_empty() {
        return;
    }
    gemv_t(alpha, m, x.len(), x, out);
}

/// Partial Cholesky (left-looking) of the lower triangle of the column-major n x n `a` (upper
/// triangle ignored): the first `p` columns become the factor columns [L11; L21], with pivots floored
/// at `floor` (which also catches NaN), and, if `update_trailing`, the trailing lower triangle becomes
/// the Schur complement A22 - L21 L21^T. With p = n this is the full Cholesky factor. The inverse
/// pivots 1 / L_jj go to `inv_diag[..p]` (the solves multiply by them: a division in the triangular
/// solves' dependency chain is slow). Returns how many pivots were floored.
pub fn chol_partial_floor(
    a: &mut [f64],
    n: usize,
    p: usize,
    floor: f64,
    update_trailing: bool,
    inv_diag: &mut [f64],
) -> usize {
    let data = &mut a[..n * n];
    let mut floored = 0;
    let last = if update_trailing { n } else { p };
    // left-looking: column j -= sum over the factor columns k < min(j, p) of L[j, k] L[j.., k], four
    // columns k per pass over column j; then the first p columns are scaled by their pivots
    for j in 0..last {
        let (left, right) = data.split_at_mut(j * n);
        let colj = &mut right[..n];
        let m = n - j;
        let col = |k: usize| &left[k * n + j..k * n + n];
        let kmax = j.min(p);
        let mut k = 0;
        while k + 4 <= kmax {
            let (c0, c1, c2, c3) = (col(k), col(k + 1), col(k + 2), col(k + 3));
            let (a0, a1, a2, a3) = (c0[0], c1[0], c2[0], c3[0]);
            let out = &mut colj[j..n];
            for i in 0..m {
                out[i] -= a0 * c0[i] + a1 * c1[i] + a2 * c2[i] + a3 * c3[i];
            }
            k += 4;
        }
        for k in k..kmax {
            let c = col(k);
            if c[0] != 0.0 {
                axpy(-c[0], c, &mut colj[j..n]);
            }
        }
        if j < p {
            let mut d = colj[j];
            if d.is_nan() || d <= floor {
                d = floor;
                floored += 1;
            }
            let l = d.sqrt();
            colj[j] = l;
            let inv = 1.0 / l;
            inv_diag[j] = inv;
            for v in colj[j + 1..n].iter_mut() {
                *v *= inv;
            }
        }
    }
    floored
}

/// Full symmetric `out` (m x m, column-major) from the lower triangle of the m x m block of the
/// column-major n x n `a` at (o, o).
pub fn symmetric_from_lower(a: &[f64], n: usize, o: usize, out: &mut [f64]) {
    let m = n - o;
    let out = &mut out[..m * m];
    for j in 0..m {
        let src = &a[(o + j) * n + o + j..(o + j + 1) * n];
        out[j * m + j..(j + 1) * m].copy_from_slice(src);
    }
    for j in 0..m {
        for i in j + 1..m {
            out[i * m + j] = out[j * m + i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn seeded(rows: usize, cols: usize, seed: u64) -> DMatrix<f64> {
        let mut s = seed;
        DMatrix::from_fn(rows, cols, |_, _| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
    }

    #[test]
    fn products_match_nalgebra() {
        for (r, c) in [(1, 1), (3, 7), (10, 10), (10, 9), (6, 19)] {
            let m = seeded(r, c, 1);
            let x = seeded(c, 1, 2).column(0).into_owned();
            let y = seeded(r, 1, 3).column(0).into_owned();
            let mut out = DVector::from_element(r, 0.25);
            mv_add(m.as_slice(), r, x.as_slice(), out.as_mut_slice());
            let want = &m * &x + DVector::from_element(r, 0.25);
            assert!((out - want).amax() < 1e-14);
            let mut out_t = DVector::from_element(c, -1.0);
            mtv_add(0.5, m.as_slice(), y.as_slice(), out_t.as_mut_slice());
            let want_t = 0.5 * m.transpose() * &y - DVector::from_element(c, 1.0);
            assert!((out_t - want_t).amax() < 1e-14);
            assert!((dot(x.as_slice(), x.as_slice()) - x.dot(&x)).abs() < 1e-14);
            assert_eq!(amax(x.as_slice()), x.amax());
        }
        assert_eq!(amax(&[]), 0.0);
        assert_eq!(amax(&[1.0, f64::NAN, -3.0]), 3.0);
        // a block of a larger matrix: rows 2..7 of columns 0..6 of a 9 x 6 matrix
        let big = seeded(9, 6, 5);
        let block = big.view((2, 0), (5, 6)).into_owned();
        let x = seeded(6, 1, 6).column(0).into_owned();
        let y = seeded(5, 1, 8).column(0).into_owned();
        let mut out = DVector::zeros(5);
        gemv(
            -2.0,
            &big.as_slice()[2..],
            9,
            5,
            x.as_slice(),
            out.as_mut_slice(),
        );
        assert!((out + 2.0 * &block * &x).amax() < 1e-14);
        let mut out_t = DVector::zeros(6);
        gemv_t(
            3.0,
            &big.as_slice()[2..],
            9,
            y.as_slice(),
            out_t.as_mut_slice(),
        );
        assert!((out_t - 3.0 * block.transpose() * &y).amax() < 1e-14);
    }

    #[test]
    fn cholesky_matches_nalgebra_and_floors_indefinite_pivots() {
        for n in [1, 4, 9, 10, 19] {
            let g = seeded(n, n, 7);
            let spd = &g * g.transpose() + DMatrix::identity(n, n);
            let mut a = spd.clone();
            assert_eq!(
                chol_partial_floor(a.as_mut_slice(), n, n, 1e-12, true, &mut vec![0.0; n]),
                0
            );
            let l = spd.clone().cholesky().unwrap().l();
            assert!((a.lower_triangle() - l).amax() < 1e-12, "n = {n}");
        }
        let mut a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -3.0]);
        assert_eq!(
            chol_partial_floor(a.as_mut_slice(), 2, 2, 1e-8, true, &mut [0.0; 2]),
            1
        );
        assert!((a[(1, 1)] - 1e-4).abs() < 1e-18);
        let mut nan = DMatrix::from_element(1, 1, f64::NAN);
        assert_eq!(
            chol_partial_floor(nan.as_mut_slice(), 1, 1, 1e-8, true, &mut [0.0]),
            1
        );
    }

    #[test]
    fn partial_cholesky_leaves_the_schur_complement() {
        let (n, p) = (19, 9);
        let g = seeded(n, n, 11);
        let spd = &g * g.transpose() + DMatrix::identity(n, n);
        let mut a = spd.clone();
        let mut inv = vec![0.0; p];
        chol_partial_floor(a.as_mut_slice(), n, p, 1e-12, true, &mut inv);
        for j in 0..p {
            assert!((inv[j] * a[(j, j)] - 1.0).abs() < 1e-14);
        }
        let a11 = spd.view((0, 0), (p, p)).into_owned();
        let a21 = spd.view((p, 0), (n - p, p)).into_owned();
        let a22 = spd.view((p, p), (n - p, n - p)).into_owned();
        let l11 = a11.clone().cholesky().unwrap().l();
        let schur = &a22 - &a21 * a11.try_inverse().unwrap() * a21.transpose();
        assert!((a.view((0, 0), (p, p)).lower_triangle() - &l11).amax() < 1e-12);
        let l21 = a21 * l11.transpose().try_inverse().unwrap();
        assert!((a.view((p, 0), (n - p, p)) - l21).amax() < 1e-12);
        let mut s = DMatrix::zeros(n - p, n - p);
        symmetric_from_lower(a.as_slice(), n, p, s.as_mut_slice());
        assert!((s - schur).amax() < 1e-12);
        // without the trailing update the trailing block is left as it was
        let mut b = spd.clone();
        chol_partial_floor(b.as_mut_slice(), n, p, 1e-12, false, &mut inv);
        assert_eq!(
            b.view((p, p), (n - p, n - p)),
            spd.view((p, p), (n - p, n - p))
        );
    }
}
