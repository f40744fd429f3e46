//! The interior point's workspace, built once per `OcpDims`: per-knot buffers (`Knot`), the sparse
//! dynamics [B A] (`SparseCols`), and the value-vector layout v = [x; u; C x + D u] of the bounds.
use super::dense::{self, add, mtv_add, mv_add};
use crate::qp::{OcpDims, OcpQp};
use nalgebra::{DMatrix, DVector};

/// The soft parts of one side (lower or upper) of every entry of v: a soft side i (`rho[i] > 0`, only
/// general rows) has a slack s >= 0 with g_lb - s <= g (or g <= g_ub + s) at the cost rho s, and the
/// multiplier `lam` of s >= 0; stationarity in s reads rho - lam_side - lam = 0. Hard sides hold zeros.
pub(super) struct SoftSide {
    /// penalty per unit of violation (0: hard)
    pub(super) rho: DVector<f64>,
    pub(super) s: DVector<f64>,
    pub(super) lam: DVector<f64>,
    pub(super) ds: DVector<f64>,
    pub(super) dlam: DVector<f64>,
    /// the predictor's steps, kept for the corrector
    pub(super) aff_ds: DVector<f64>,
    pub(super) aff_dlam: DVector<f64>,
    /// complementarity right-hand side of lam s
    pub(super) rc: DVector<f64>,
    /// stationarity residual rho - lam_side - lam
    pub(super) rs: DVector<f64>,
}

impl SoftSide {
    fn new(nv: usize) -> SoftSide {
        let z = || DVector::zeros(nv);
        SoftSide {
            rho: z(),
            s: z(),
            lam: z(),
            ds: z(),
            dlam: z(),
            aff_ds: z(),
            aff_dlam: z(),
            rc: z(),
            rs: z(),
        }
    }
}

/// Per-knot buffers. The "value vector" of knot k is v = [x_k; u_k; C_k x_k + D_k u_k] (no u at k = N);
/// every entry of v may have a lower and an upper side.
pub(super) struct Knot {
    pub(super) nu: usize,
    pub(super) ng: usize,
    // bounds on v and which sides exist (1.0 / 0.0)
    pub(super) lb: DVector<f64>,
    pub(super) ub: DVector<f64>,
    pub(super) has_l: DVector<f64>,
    pub(super) has_u: DVector<f64>,
    /// slacks of the soft sides (general rows with a penalty)
    pub(super) soft_l: SoftSide,
    pub(super) soft_u: SoftSide,
    /// whether any side of this knot is soft
    pub(super) any_soft: bool,
    // iterate
    pub(super) x: DVector<f64>,
    pub(super) u: DVector<f64>,
    pub(super) pi: DVector<f64>, // multiplier of the dynamics k -> k+1 (k < N)
    pub(super) lam_l: DVector<f64>,
    pub(super) lam_u: DVector<f64>,
    pub(super) t_l: DVector<f64>,
    pub(super) t_u: DVector<f64>,
    /// 1 / t_l and 1 / t_u, formed once per iteration by `factorise` (the Newton solves multiply by them)
    pub(super) inv_t_l: DVector<f64>,
    pub(super) inv_t_u: DVector<f64>,
    // residuals
    pub(super) v: DVector<f64>,
    pub(super) rp_l: DVector<f64>,
    pub(super) rp_u: DVector<f64>,
    pub(super) rdyn: DVector<f64>,
    /// H w + h (the gradient of the cost at the iterate, no multipliers)
    pub(super) grad_x: DVector<f64>,
    pub(super) grad_u: DVector<f64>,
    // Newton system
    pub(super) hbar_q: DMatrix<f64>,
    pub(super) hbar_s: DMatrix<f64>,
    pub(super) hbar_r: DMatrix<f64>,
    pub(super) g_x: DVector<f64>,
    pub(super) g_u: DVector<f64>,
    /// [Huu Hux; Hxu Hxx] of the Q-function (lower triangle, u first) after the partial Cholesky: the
    /// u columns hold chol(Huu) and L_xu, the bottom-right block the Schur complement P_k (k < N)
    pub(super) fac: DMatrix<f64>,
    /// 1 / the diagonal of chol(Huu) in `fac`
    pub(super) fac_inv_diag: DVector<f64>,
    /// P_{k+1} [B A] (nx x nz) of the backward recursion
    pub(super) wbuf: DMatrix<f64>,
    /// the non-zeros of [B A] by column, found once per solve (k < N)
    pub(super) ba: SparseCols,
    /// S_k = 0 and R_k diagonal, found once per solve
    pub(super) s_zero: bool,
    pub(super) r_diagonal: bool,
    /// the cost-to-go Hessian P_k (full, symmetric), from the trailing block of `fac` (1 <= k < N) or
    /// Qbar_N (k = N)
    pub(super) p_mat: DMatrix<f64>,
    pub(super) p_vec: DVector<f64>,
    /// Luu^-1 hu of the backward pass
    pub(super) y_ff: DVector<f64>,
    // steps
    pub(super) dx: DVector<f64>,
    pub(super) du: DVector<f64>,
    pub(super) pi_new: DVector<f64>,
    pub(super) dv: DVector<f64>,
    pub(super) dlam_l: DVector<f64>,
    pub(super) dlam_u: DVector<f64>,
    pub(super) dt_l: DVector<f64>,
    pub(super) dt_u: DVector<f64>,
    // step saved during iterative refinement
    pub(super) ref_dx: DVector<f64>,
    pub(super) ref_du: DVector<f64>,
    pub(super) ref_pi: DVector<f64>,
    pub(super) g0_x: DVector<f64>,
    pub(super) g0_u: DVector<f64>,
    // affine (predictor) steps of t and lam, kept for the corrector
    pub(super) aff_dt_l: DVector<f64>,
    pub(super) aff_dt_u: DVector<f64>,
    pub(super) aff_dlam_l: DVector<f64>,
    pub(super) aff_dlam_u: DVector<f64>,
    // complementarity right-hand side
    pub(super) rc_l: DVector<f64>,
    pub(super) rc_u: DVector<f64>,
    /// the step and right-hand side a centrality corrector may have to restore
    pub(super) saved: SavedStep,
    // scratch
    pub(super) tmp_x: DVector<f64>,
    pub(super) tmp_x2: DVector<f64>,
    pub(super) tmp_u: DVector<f64>,
    pub(super) tmp_v: DVector<f64>,
    pub(super) tmp_g: DVector<f64>,
}

impl Knot {
    /// Keep the Newton step and its complementarity right-hand side (`SavedStep`).
    pub(super) fn save_step(&mut self) {
        let sv = &mut self.saved;
        sv.dx.copy_from(&self.dx);
        sv.du.copy_from(&self.du);
        sv.pi_new.copy_from(&self.pi_new);
        sv.dt_l.copy_from(&self.dt_l);
        sv.dt_u.copy_from(&self.dt_u);
        sv.dlam_l.copy_from(&self.dlam_l);
        sv.dlam_u.copy_from(&self.dlam_u);
        sv.rc_l.copy_from(&self.rc_l);
        sv.rc_u.copy_from(&self.rc_u);
    }

    /// Bring back the step kept by `save_step`.
    pub(super) fn restore_step(&mut self) {
        let sv = &self.saved;
        self.dx.copy_from(&sv.dx);
        self.du.copy_from(&sv.du);
        self.pi_new.copy_from(&sv.pi_new);
        self.dt_l.copy_from(&sv.dt_l);
        self.dt_u.copy_from(&sv.dt_u);
        self.dlam_l.copy_from(&sv.dlam_l);
        self.dlam_u.copy_from(&sv.dlam_u);
        self.rc_l.copy_from(&sv.rc_l);
        self.rc_u.copy_from(&sv.rc_u);
    }

    /// The entries of v that can be soft: the general rows (the last `ng`).
    pub(super) fn soft_rows(&self) -> std::ops::Range<usize> {
        self.v.len() - self.ng..self.v.len()
    }

    fn new(nx: usize, nu: usize, ng: usize, has_next: bool) -> Knot {
        let nv = nx + nu + ng;
        let z = |n: usize| DVector::zeros(n);
        let m = |r: usize, c: usize| DMatrix::zeros(r, c);
        let nxp = if has_next { nx } else { 0 };
        Knot {
            nu,
            ng,
            lb: z(nv),
            ub: z(nv),
            has_l: z(nv),
            has_u: z(nv),
            soft_l: SoftSide::new(nv),
            soft_u: SoftSide::new(nv),
            any_soft: false,
            x: z(nx),
            u: z(nu),
            pi: z(nxp),
            lam_l: z(nv),
            lam_u: z(nv),
            t_l: DVector::from_element(nv, 1.0),
            t_u: DVector::from_element(nv, 1.0),
            inv_t_l: DVector::from_element(nv, 1.0),
            inv_t_u: DVector::from_element(nv, 1.0),
            v: z(nv),
            rp_l: z(nv),
            rp_u: z(nv),
            rdyn: z(nxp),
            grad_x: z(nx),
            grad_u: z(nu),
            hbar_q: m(nx, nx),
            hbar_s: m(nu, nx),
            hbar_r: m(nu, nu),
            g_x: z(nx),
            g_u: z(nu),
            fac: m(nu + nx, nu + nx),
            fac_inv_diag: z(nu),
            wbuf: m(nx, nu + nx),
            ba: SparseCols::with_capacity(nu + nx, nx * (nu + nx)),
            s_zero: false,
            r_diagonal: false,
            p_mat: m(nx, nx),
            p_vec: z(nx),
            y_ff: z(nu),
            dx: z(nx),
            du: z(nu),
            pi_new: z(nxp),
            ref_dx: z(nx),
            ref_du: z(nu),
            ref_pi: z(nxp),
            g0_x: z(nx),
            g0_u: z(nu),
            dv: z(nv),
            dlam_l: z(nv),
            dlam_u: z(nv),
            dt_l: z(nv),
            dt_u: z(nv),
            aff_dt_l: z(nv),
            aff_dt_u: z(nv),
            aff_dlam_l: z(nv),
            aff_dlam_u: z(nv),
            rc_l: z(nv),
            rc_u: z(nv),
            saved: SavedStep::new(nx, nu, nv, nxp),
            tmp_x: z(nx),
            tmp_x2: z(nx),
            tmp_u: z(nu),
            tmp_v: z(nv),
            tmp_g: z(ng),
        }
    }
}

/// A Newton step of one knot (the parts a step is taken with: dv is not kept) and its complementarity
/// right-hand side, kept while a centrality corrector is tried (`interior_point::centrality_correctors`).
pub(super) struct SavedStep {
    pub(super) dx: DVector<f64>,
    pub(super) du: DVector<f64>,
    pub(super) pi_new: DVector<f64>,
    pub(super) dt_l: DVector<f64>,
    pub(super) dt_u: DVector<f64>,
    pub(super) dlam_l: DVector<f64>,
    pub(super) dlam_u: DVector<f64>,
    pub(super) rc_l: DVector<f64>,
    pub(super) rc_u: DVector<f64>,
}

impl SavedStep {
    fn new(nx: usize, nu: usize, nv: usize, nxp: usize) -> Self {
        let z = |n: usize| DVector::zeros(n);
        SavedStep {
            dx: z(nx),
            du: z(nu),
            pi_new: z(nxp),
            dt_l: z(nv),
            dt_u: z(nv),
            dlam_l: z(nv),
            dlam_u: z(nv),
            rc_l: z(nv),
            rc_u: z(nv),
        }
    }
}

/// A matrix stored by columns, non-zeros only. The dynamics [B A] of a mobile manipulator are mostly
/// zeros (A = I plus the heading column, B = the wheel columns plus dt I for the arm): using only the
/// non-zeros makes the Riccati step O(nz^2) per knot instead of O(nz nx^2).
pub(super) struct SparseCols {
    pub(super) ptr: Vec<usize>,
    pub(super) row: Vec<usize>,
    pub(super) val: Vec<f64>,
}

impl SparseCols {
    pub(super) fn with_capacity(ncols: usize, nnz: usize) -> Self {
        SparseCols {
            ptr: Vec::with_capacity(ncols + 1),
            row: Vec::with_capacity(nnz),
            val: Vec::with_capacity(nnz),
        }
    }

    /// Load the non-zeros of [B A] (no allocation: the capacity is the dense size).
    pub(super) fn load(&mut self, b: &DMatrix<f64>, a: &DMatrix<f64>) {
        self.ptr.clear();
        self.row.clear();
        self.val.clear();
        self.ptr.push(0);
        for m in [b, a] {
            // column-major storage: one contiguous run per column
            let (rows, data) = (m.nrows(), m.as_slice());
            for j in 0..m.ncols() {
                for (r, &v) in data[j * rows..(j + 1) * rows].iter().enumerate() {
                    if v != 0.0 {
                        self.row.push(r);
                        self.val.push(v);
                    }
                }
                self.ptr.push(self.row.len());
            }
        }
    }

    /// Column j as (rows, values).
    #[inline]
    pub(super) fn col(&self, j: usize) -> (&[usize], &[f64]) {
        let (s, e) = (self.ptr[j], self.ptr[j + 1]);
        (&self.row[s..e], &self.val[s..e])
    }

    /// out += [B A] [u; x]
    pub(super) fn mul_add(&self, u: &[f64], x: &[f64], out: &mut [f64]) {
        let nu = u.len();
        for (j, &wj) in u.iter().enumerate() {
            self.col_axpy(j, wj, out);
        }
        for (j, &wj) in x.iter().enumerate() {
            self.col_axpy(nu + j, wj, out);
        }
    }

    /// out += w [B A][:, j]
    #[inline]
    pub(super) fn col_axpy(&self, j: usize, w: f64, out: &mut [f64]) {
        if w != 0.0 {
            let (rows, vals) = self.col(j);
            for (&r, &v) in rows.iter().zip(vals) {
                out[r] += v * w;
            }
        }
    }

    /// [B A][:, j]^T v
    #[inline]
    pub(super) fn col_dot(&self, j: usize, v: &[f64]) -> f64 {
        let (rows, vals) = self.col(j);
        let mut s = 0.0;
        for (&r, &val) in rows.iter().zip(vals) {
            s += val * v[r];
        }
        s
    }

    /// out_u += B^T v, out_x += A^T v
    pub(super) fn tr_mul_add(&self, v: &[f64], out_u: &mut [f64], out_x: &mut [f64]) {
        let nu = out_u.len();
        for (j, o) in out_u.iter_mut().enumerate() {
            *o += self.col_dot(j, v);
        }
        for (j, o) in out_x.iter_mut().enumerate() {
            *o += self.col_dot(nu + j, v);
        }
    }
}

pub(super) struct Workspace {
    pub(super) dims: OcpDims,
    pub(super) knots: Vec<Knot>,
    /// number of inequality sides that exist
    pub(super) m: usize,
}

impl Workspace {
    pub(super) fn new(dims: &OcpDims) -> Workspace {
        let knots = (0..=dims.n)
            .map(|k| {
                let nu = if k < dims.n { dims.nu } else { 0 };
                Knot::new(dims.nx, nu, dims.ng[k], k < dims.n)
            })
            .collect();
        Workspace {
            dims: dims.clone(),
            knots,
            m: 0,
        }
    }
}

/// dst = src (same length)
#[inline]
pub(super) fn copy(dst: &mut DVector<f64>, src: &DVector<f64>) {
    dst.as_mut_slice().copy_from_slice(src.as_slice());
}

pub(super) fn amax(v: &DVector<f64>) -> f64 {
    dense::amax(v.as_slice())
}

/// Copy the bounds of `qp` into the value-vector layout and count the sides.
pub(super) fn load_bounds(ws: &mut Workspace, qp: &OcpQp) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    let mut m = 0;
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        if k < n {
            kn.ba.load(&qp.b[k], &qp.a[k]);
            kn.s_zero = qp.s_mat[k].iter().all(|&v| v == 0.0);
            let r = &qp.r_mat[k];
            kn.r_diagonal = r
                .as_slice()
                .iter()
                .enumerate()
                .all(|(e, &v)| v == 0.0 || e % (kn.nu + 1) == 0);
        }
        let nu = kn.nu;
        for i in 0..nx {
            let (l, u) = if k >= 1 {
                (qp.x_lb[k][i], qp.x_ub[k][i])
            } else {
                (f64::NEG_INFINITY, f64::INFINITY)
            };
            kn.lb[i] = l;
            kn.ub[i] = u;
        }
        if k < n {
            for i in 0..nu {
                kn.lb[nx + i] = qp.u_lb[k][i];
                kn.ub[nx + i] = qp.u_ub[k][i];
            }
        }
        for i in 0..kn.ng {
            kn.lb[nx + nu + i] = qp.g_lb[k][i];
            kn.ub[nx + nu + i] = qp.g_ub[k][i];
        }
        for i in 0..kn.v.len() {
            kn.has_l[i] = f64::from(u8::from(kn.lb[i].is_finite()));
            kn.has_u[i] = f64::from(u8::from(kn.ub[i].is_finite()));
            m += (kn.has_l[i] + kn.has_u[i]) as usize;
        }
        // the soft sides: only where this QP or the one before had any (all-hard knots keep their
        // slack entries at zero)
        let penalised = qp.g_penalty[k].iter().any(|&rho| rho > 0.0);
        if penalised || kn.any_soft {
            m += load_soft_sides(kn, qp.g_penalty[k].as_slice(), nx + nu);
        }
    }
    ws.m = m;
}

/// The penalties of a knot's soft rows (`g_penalty`, rows from `g0` in the value vector) on the sides
/// that exist, with the slacks of hard sides cleared (a solve before may have left one there); sets
/// `any_soft` and returns the number of complementary pairs the slacks add (lam_s s per soft side).
fn load_soft_sides(kn: &mut Knot, g_penalty: &[f64], g0: usize) -> usize {
    kn.soft_l.rho.fill(0.0);
    kn.soft_u.rho.fill(0.0);
    for (i, &rho) in g_penalty.iter().enumerate() {
        if rho > 0.0 {
            // a side that does not exist has no slack either
            kn.soft_l.rho[g0 + i] = rho * kn.has_l[g0 + i];
            kn.soft_u.rho[g0 + i] = rho * kn.has_u[g0 + i];
        }
    }
    let mut pairs = 0;
    for i in 0..kn.v.len() {
        for side in [&mut kn.soft_l, &mut kn.soft_u] {
            if side.rho[i] == 0.0 {
                side.s[i] = 0.0;
                side.lam[i] = 0.0;
                side.ds[i] = 0.0;
                side.dlam[i] = 0.0;
            } else {
                pairs += 1;
            }
        }
    }
    kn.any_soft = pairs > 0;
    pairs
}

/// out = [x; u; C x + D u], the value-vector layout.
pub(super) fn stack_value_vector(
    out: &mut DVector<f64>,
    x: &DVector<f64>,
    u: &DVector<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
) {
    let (nx, nu, ng) = (x.len(), u.len(), c.nrows());
    let o = out.as_mut_slice();
    o[..nx].copy_from_slice(x.as_slice());
    o[nx..nx + nu].copy_from_slice(u.as_slice());
    if ng > 0 {
        let g = &mut o[nx + nu..nx + nu + ng];
        g.fill(0.0);
        mv_add(c.as_slice(), ng, x.as_slice(), g);
        if nu > 0 {
            mv_add(d.as_slice(), ng, u.as_slice(), g);
        }
    }
}

/// Map a value-vector quantity y = [y_x; y_u; y_g] back to the variables: out_x += y_x + C^T y_g,
/// out_u += y_u + D^T y_g (out_u is empty at the last knot, which has no u).
pub(super) fn map_to_xu(
    y: &[f64],
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
    out_x: &mut [f64],
    out_u: &mut [f64],
) {
    let (nx, nu, ng) = (out_x.len(), out_u.len(), c.nrows());
    add(&y[..nx], out_x);
    add(&y[nx..nx + nu], out_u);
    if ng > 0 {
        let yg = &y[nx + nu..nx + nu + ng];
        mtv_add(1.0, c.as_slice(), yg, out_x);
        if nu > 0 {
            mtv_add(1.0, d.as_slice(), yg, out_u);
        }
    }
}

/// v = [x; u; C x + D u] at knot k.
pub(super) fn eval_v(kn: &mut Knot, qp: &OcpQp, k: usize) {
    stack_value_vector(&mut kn.v, &kn.x, &kn.u, &qp.c_mat[k], &qp.d_mat[k]);
}
