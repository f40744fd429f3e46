//! The Riccati recursion: the barrier-condensed stage Hessians and their factorisation by a backward
//! pass (`factorise`), and the backward-forward solve of the LQ subproblem with it (`solve_lq`).
use super::dense::{axpy, chol_partial_floor, dot, gemv, gemv_t, mv_add, symmetric_from_lower};
use super::workspace::{copy, Workspace};
use crate::qp::OcpQp;

/// Condensed Hessians with the barrier terms, and the Riccati factorisation (see `Knot::fac`).
/// Returns the number of floored pivots.
pub(super) fn factorise(ws: &mut Workspace, qp: &OcpQp, floor: f64) -> usize {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    for (k, kn) in ws.knots.iter_mut().enumerate() {
        let nu = kn.nu;
        // diag of the barrier in v-space, into tmp_v; the inverse slacks for the Newton solves
        {
            let nv = kn.v.len();
            let (hl, hu) = (&kn.has_l.as_slice()[..nv], &kn.has_u.as_slice()[..nv]);
            let (ll, lu) = (&kn.lam_l.as_slice()[..nv], &kn.lam_u.as_slice()[..nv]);
            let (tl, tu) = (&kn.t_l.as_slice()[..nv], &kn.t_u.as_slice()[..nv]);
            let (itl, itu) = (
                &mut kn.inv_t_l.as_mut_slice()[..nv],
                &mut kn.inv_t_u.as_mut_slice()[..nv],
            );
            let d = &mut kn.tmp_v.as_mut_slice()[..nv];
            for i in 0..nv {
                itl[i] = 1.0 / tl[i];
                itu[i] = 1.0 / tu[i];
            }
            if kn.any_soft {
                // a soft side's slack s (multiplier lam_s) eliminated: t becomes t + lam s / lam_s
                for (side, t, lam, it) in [
                    (&kn.soft_l, tl, ll, &mut *itl),
                    (&kn.soft_u, tu, lu, &mut *itu),
                ] {
                    for i in nv - kn.ng..nv {
                        if side.rho[i] > 0.0 {
                            it[i] = 1.0 / (t[i] + lam[i] * side.s[i] / side.lam[i]);
                        }
                    }
                }
            }
            for i in 0..nv {
                d[i] = hl[i] * ll[i] * itl[i] + hu[i] * lu[i] * itu[i];
            }
        }
        kn.hbar_q.copy_from(&qp.q_mat[k]);
        for i in 0..nx {
            kn.hbar_q[(i, i)] += kn.tmp_v[i];
        }
        if nu > 0 {
            kn.hbar_s.copy_from(&qp.s_mat[k]);
            kn.hbar_r.copy_from(&qp.r_mat[k]);
            for i in 0..nu {
                kn.hbar_r[(i, i)] += kn.tmp_v[nx + i];
            }
        }
        if kn.ng > 0 {
            // rank-one updates d_r c_r c_r^T (rows of C and D copied out, they are strided)
            let (cm, dm) = (&qp.c_mat[k], &qp.d_mat[k]);
            for r in 0..kn.ng {
                let d = kn.tmp_v[nx + nu + r];
                if d == 0.0 {
                    continue;
                }
                for j in 0..nx {
                    kn.tmp_x2[j] = cm[(r, j)];
                }
                let c = kn.tmp_x2.as_slice();
                let hq = kn.hbar_q.as_mut_slice();
                for j in 0..nx {
                    if c[j] != 0.0 {
                        axpy(d * c[j], c, &mut hq[j * nx..(j + 1) * nx]);
                    }
                }
                if nu > 0 {
                    let mut any = false;
                    for j in 0..nu {
                        kn.tmp_u[j] = dm[(r, j)];
                        any |= kn.tmp_u[j] != 0.0;
                    }
                    if any {
                        let du = kn.tmp_u.as_slice();
                        // S (nu x nx) += d D_r^T C_r, R += d D_r^T D_r
                        let hs = kn.hbar_s.as_mut_slice();
                        for j in 0..nx {
                            axpy(d * c[j], du, &mut hs[j * nu..(j + 1) * nu]);
                        }
                        let hr = kn.hbar_r.as_mut_slice();
                        for j in 0..nu {
                            axpy(d * du[j], du, &mut hr[j * nu..(j + 1) * nu]);
                        }
                    }
                }
            }
        }
    }
    // backward recursion: F = [Rbar Sbar; Sbar^T Qbar] + [B A]^T P_{k+1} [B A], with [B A] used by its
    // non-zeros; a partial Cholesky of the u columns of F leaves P_k (its Schur complement) in the
    // trailing block. P_N = Qbar_N.
    let mut floored = 0;
    {
        let kn = &mut ws.knots[n];
        kn.p_mat.copy_from(&kn.hbar_q);
    }
    for k in (0..n).rev() {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let next = &tail[0];
        let nu = kn.nu;
        let nz = nu + nx;
        {
            // W = P [B A] (nx x nz), column j = sum over the non-zeros (r, v) of column j of v P[:, r]
            let p = next.p_mat.as_slice();
            let w = kn.wbuf.as_mut_slice();
            w.fill(0.0);
            for j in 0..nz {
                let out = &mut w[j * nx..(j + 1) * nx];
                let (rows, vals) = kn.ba.col(j);
                for (&r, &v) in rows.iter().zip(vals) {
                    axpy(v, &p[r * nx..(r + 1) * nx], out);
                }
            }
        }
        {
            let (hq, hs, hr) = (
                kn.hbar_q.as_slice(),
                kn.hbar_s.as_slice(),
                kn.hbar_r.as_slice(),
            );
            let w = kn.wbuf.as_slice();
            let f = kn.fac.as_mut_slice();
            for j in 0..nz {
                let col = &mut f[j * nz..(j + 1) * nz];
                if j < nu {
                    col[j..nu].copy_from_slice(&hr[j * nu + j..(j + 1) * nu]);
                    // rows of x: S^T[:, j] = S[j, :], a row of the column-major S (stride nu)
                    for (i, c) in col[nu..nz].iter_mut().enumerate() {
                        *c = hs[i * nu + j];
                    }
                } else {
                    let jx = j - nu;
                    col[j..nz].copy_from_slice(&hq[jx * nx + jx..(jx + 1) * nx]);
                }
            }
            // lower triangle += [B A]^T W: row i gets sum over the non-zeros (r, v) of column i of
            // [B A] of v W[r, j], j <= i (W column-major, stride nx; F column-major, stride nz)
            for i in 0..nz {
                let (rows, vals) = kn.ba.col(i);
                for (&r, &v) in rows.iter().zip(vals) {
                    let (wr, fi) = (&w[r..], &mut f[i..]);
                    for j in 0..=i {
                        fi[j * nz] += v * wr[j * nx];
                    }
                }
            }
        }
        // at k = 0 the x rows are not needed beyond L_xu (x_0 is fixed)
        floored += chol_partial_floor(
            kn.fac.as_mut_slice(),
            nz,
            nu,
            floor,
            k >= 1,
            kn.fac_inv_diag.as_mut_slice(),
        );
        if k >= 1 {
            symmetric_from_lower(kn.fac.as_slice(), nz, nu, kn.p_mat.as_mut_slice());
        }
    }
    floored
}

/// Solve the LQ subproblem min sum 1/2 w^T Hbar w + g^T w s.t. dx_{k+1} = A dx + B du + e_k, dx_0 = 0,
/// with the factorisation in the workspace; e_k = rdyn_k if `with_dynamics_residual`, else 0.
/// Writes dx, du and the multipliers pi_new (= P_{k+1} dx_{k+1} + p_{k+1}).
pub(super) fn solve_lq(ws: &mut Workspace, with_dynamics_residual: bool) {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    // backward: t = p_{k+1} + P_{k+1} e, hu = g_u + B^T t, hx = g_x + A^T t, y = Luu^-1 hu,
    // p_k = hx - Lxu y
    {
        let kn = &mut ws.knots[n];
        copy(&mut kn.p_vec, &kn.g_x);
    }
    for k in (0..n).rev() {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let next = &tail[0];
        copy(&mut kn.tmp_x, &next.p_vec);
        if with_dynamics_residual {
            mv_add(
                next.p_mat.as_slice(),
                nx,
                kn.rdyn.as_slice(),
                kn.tmp_x.as_mut_slice(),
            );
        }
        let nu = kn.nu;
        let nz = nu + nx;
        copy(&mut kn.y_ff, &kn.g_u);
        copy(&mut kn.p_vec, &kn.g_x);
        kn.ba.tr_mul_add(
            kn.tmp_x.as_slice(),
            kn.y_ff.as_mut_slice(),
            kn.p_vec.as_mut_slice(),
        );
        let f = kn.fac.as_slice();
        let inv = kn.fac_inv_diag.as_slice();
        let y = kn.y_ff.as_mut_slice();
        for j in 0..nu {
            y[j] *= inv[j];
            let yj = y[j];
            axpy(-yj, &f[j * nz + j + 1..j * nz + nu], &mut y[j + 1..nu]);
        }
        if k >= 1 {
            // p -= L_xu y
            gemv(-1.0, &f[nu..], nz, nx, y, kn.p_vec.as_mut_slice());
        }
    }
    // forward: du = -Luu^-T (y + Lxu^T dx), dx_{k+1} = e + A dx + B du, pi = p_{k+1} + P_{k+1} dx_{k+1}
    ws.knots[0].dx.fill(0.0);
    for k in 0..n {
        let (head, tail) = ws.knots.split_at_mut(k + 1);
        let kn = &mut head[k];
        let nu = kn.nu;
        let nz = nu + nx;
        {
            let f = kn.fac.as_slice();
            let inv = kn.fac_inv_diag.as_slice();
            let dx = kn.dx.as_slice();
            let y = kn.y_ff.as_slice();
            let z = kn.du.as_mut_slice();
            // z = y + L_xu^T dx
            z.copy_from_slice(y);
            gemv_t(1.0, &f[nu..], nz, dx, z);
            for j in (0..nu).rev() {
                let s = z[j] - dot(&f[j * nz + j + 1..j * nz + nu], &z[j + 1..nu]);
                z[j] = s * inv[j];
            }
            for v in z.iter_mut() {
                *v = -*v;
            }
        }
        let next = &mut tail[0];
        if with_dynamics_residual {
            copy(&mut next.dx, &kn.rdyn);
        } else {
            next.dx.fill(0.0);
        }
        kn.ba
            .mul_add(kn.du.as_slice(), kn.dx.as_slice(), next.dx.as_mut_slice());
        copy(&mut kn.pi_new, &next.p_vec);
        mv_add(
            next.p_mat.as_slice(),
            nx,
            next.dx.as_slice(),
            kn.pi_new.as_mut_slice(),
        );
    }
}
