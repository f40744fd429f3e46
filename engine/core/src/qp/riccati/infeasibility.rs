//! The primal infeasibility certificate: a Farkas test on the growing multipliers of the iterate.
use super::workspace::{amax, Workspace};
use crate::qp::OcpQp;

/// Farkas test on the current multipliers: y = (pi, lam) / scale with A^T y ~ 0 (the stationarity of
/// the constraints alone) and a positive dual value means no primal point can exist.
pub(super) fn primal_infeasible(ws: &mut Workspace, qp: &OcpQp) -> bool {
    let (n, nx) = (ws.dims.n, ws.dims.nx);
    let mut scale = 0.0f64;
    for kn in &ws.knots {
        scale = scale
            .max(amax(&kn.lam_l))
            .max(amax(&kn.lam_u))
            .max(amax(&kn.pi));
    }
    if scale.is_nan() || scale <= 1e3 {
        return false;
    }
    let inv = 1.0 / scale;
    let mut delta = 0.0;
    let mut r = 0.0f64;
    for k in 0..=n {
        let (head, tail) = ws.knots.split_at_mut(k);
        let kn = &mut tail[0];
        let nu = kn.nu;
        for i in 0..kn.v.len() {
            // soft sides can always be satisfied (their multipliers stay below the penalty): they
            // take no part in a certificate
            let lu = if kn.soft_u.rho[i] > 0.0 {
                0.0
            } else {
                kn.lam_u[i]
            };
            let ll = if kn.soft_l.rho[i] > 0.0 {
                0.0
            } else {
                kn.lam_l[i]
            };
            kn.tmp_v[i] = (lu - ll) * inv;
            if kn.has_u[i] > 0.0 {
                delta -= lu * inv * kn.ub[i];
            }
            if kn.has_l[i] > 0.0 {
                delta += ll * inv * kn.lb[i];
            }
        }
        if k < n {
            delta += kn.pi.dot(&qp.c[k]) * inv;
        }
        if k == 0 {
            // constants from the fixed x_0
            if n > 0 {
                kn.tmp_x.gemv(1.0, &qp.a[0], &qp.x0, 0.0);
                delta += kn.pi.dot(&kn.tmp_x) * inv;
            }
            if kn.ng > 0 {
                kn.tmp_g.gemv(1.0, &qp.c_mat[0], &qp.x0, 0.0);
                delta += kn.tmp_g.dot(&kn.tmp_v.rows(nx + nu, kn.ng));
            }
        } else {
            kn.tmp_x2.copy_from(&kn.tmp_v.rows(0, nx));
            if kn.ng > 0 {
                kn.tmp_x2
                    .gemv_tr(1.0, &qp.c_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
            }
            if k < n {
                kn.tmp_x2.gemv_tr(inv, &qp.a[k], &kn.pi, 1.0);
            }
            kn.tmp_x2.axpy(-inv, &head[k - 1].pi, 1.0);
            r = r.max(amax(&kn.tmp_x2));
        }
        if k < n {
            kn.tmp_u.copy_from(&kn.tmp_v.rows(nx, nu));
            if kn.ng > 0 {
                kn.tmp_u
                    .gemv_tr(1.0, &qp.d_mat[k], &kn.tmp_v.rows(nx + nu, kn.ng), 1.0);
            }
            kn.tmp_u.gemv_tr(inv, &qp.b[k], &kn.pi, 1.0);
            r = r.max(amax(&kn.tmp_u));
        }
    }
    delta > 1e-6 && r <= 1e-6 * delta.max(1e-3)
}
