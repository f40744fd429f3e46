//! The whole-body kinematic model: continuous dynamics xdot = f(x, u) (paper eq. 2-4) and its RK4
//! discretisation x+ = F(x, u, dt) with exact sensitivities A = dF/dx, B = dF/du.
//! f depends on the state only through theta, so df/dx has a single non-zero column (theta); RK4 uses that.
use super::robot::{BaseKind, RobotModel};
use nalgebra::{DMatrix, DVector};

/// Buffers for RK4 with sensitivities, sized for one model.
#[derive(Clone, Debug)]
pub struct Rk4Workspace {
    k: [DVector<f64>; 4],
    xs: DVector<f64>,
    /// d k_i / d x and d k_i / d u
    dk_dx: [DMatrix<f64>; 4],
    dk_du: [DMatrix<f64>; 4],
    fu: DMatrix<f64>,
    ftheta: DVector<f64>,
}

impl Rk4Workspace {
    pub fn new(model: &RobotModel) -> Self {
        let (nx, nu) = (model.nx(), model.nu());
        Rk4Workspace {
            k: std::array::from_fn(|_| DVector::zeros(nx)),
            xs: DVector::zeros(nx),
            dk_dx: std::array::from_fn(|_| DMatrix::zeros(nx, nx)),
            dk_du: std::array::from_fn(|_| DMatrix::zeros(nx, nu)),
            fu: DMatrix::zeros(nx, nu),
            ftheta: DVector::zeros(nx),
        }
    }
}

impl RobotModel {
    /// Base velocity in the body frame (forward, sideways, turn rate) for control `u`.
    pub fn base_twist(&self, u: &[f64]) -> (f64, f64, f64) {
        match self.base {
            BaseKind::DiffDrive {
                wheel_radius: r,
                track_width: l,
            } => (0.5 * r * (u[0] + u[1]), 0.0, r / l * (u[1] - u[0])),
            BaseKind::Omni => (u[0], u[1], u[2]),
        }
    }

    /// xdot = f(x, u).
    pub fn f(&self, x: &[f64], u: &[f64], xdot: &mut DVector<f64>) {
        let nb = self.base.n_controls();
        let (vx, vy, w) = self.base_twist(u);
        let (c, s) = (x[2].cos(), x[2].sin());
        xdot[0] = c * vx - s * vy;
        xdot[1] = s * vx + c * vy;
        xdot[2] = w;
        for i in 0..self.n_arm() {
            xdot[3 + i] = u[nb + i];
        }
    }

    /// df/du at (x): base rows depend on theta, arm rows are the identity.
    fn f_u(&self, x: &[f64], fu: &mut DMatrix<f64>) {
        fu.fill(0.0);
        let nb = self.base.n_controls();
        let (c, s) = (x[2].cos(), x[2].sin());
        match self.base {
            BaseKind::DiffDrive {
                wheel_radius: r,
                track_width: l,
            } => {
                for col in 0..2 {
                    fu[(0, col)] = 0.5 * r * c;
                    fu[(1, col)] = 0.5 * r * s;
                }
                fu[(2, 0)] = -r / l;
                fu[(2, 1)] = r / l;
            }
            BaseKind::Omni => {
                fu[(0, 0)] = c;
                fu[(0, 1)] = -s;
                fu[(1, 0)] = s;
                fu[(1, 1)] = c;
                fu[(2, 2)] = 1.0;
            }
        }
        for i in 0..self.n_arm() {
            fu[(3 + i, nb + i)] = 1.0;
        }
    }

    /// df/dtheta (the only non-zero column of df/dx).
    fn f_theta(&self, x: &[f64], u: &[f64], ft: &mut DVector<f64>) {
        ft.fill(0.0);
        let (vx, vy, _) = self.base_twist(u);
        let (c, s) = (x[2].cos(), x[2].sin());
        ft[0] = -s * vx - c * vy;
        ft[1] = c * vx - s * vy;
    }

    /// One RK4 step: x_next = F(x, u, dt). With `sens = Some((A, B))` also the exact derivatives of F.
    pub fn rk4(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        x_next: &mut DVector<f64>,
        sens: Option<(&mut DMatrix<f64>, &mut DMatrix<f64>)>,
        ws: &mut Rk4Workspace,
    ) {
        let nx = self.nx();
        let with_sens = sens.is_some();
        let coeffs = [0.0, 0.5 * dt, 0.5 * dt, dt];
        for i in 0..4 {
            // intermediate state xs = x + c_i k_{i-1}
            ws.xs.copy_from_slice(x);
            if i > 0 {
                let (prev, _) = ws.k.split_at_mut(i);
                ws.xs.axpy(coeffs[i], &prev[i - 1], 1.0);
            }
            let xs = ws.xs.as_slice();
            self.f(xs, u, &mut ws.k[i]);
            if with_sens {
                self.f_u(xs, &mut ws.fu);
                self.f_theta(xs, u, &mut ws.ftheta);
                // dk_i/dx = f_x(xs) (I + c_i dk_{i-1}/dx) = ftheta * (e_theta + c_i dk_{i-1}/dx[theta, :])
                // dk_i/du = f_x(xs) c_i dk_{i-1}/du + f_u(xs)
                let (prev_x, cur_x) = ws.dk_dx.split_at_mut(i);
                let (prev_u, cur_u) = ws.dk_du.split_at_mut(i);
                let (dkx, dku) = (&mut cur_x[0], &mut cur_u[0]);
                dku.copy_from(&ws.fu);
                for col in 0..nx {
                    let mut g = if col == 2 { 1.0 } else { 0.0 };
                    if i > 0 {
                        g += coeffs[i] * prev_x[i - 1][(2, col)];
                    }
                    for row in 0..nx {
                        dkx[(row, col)] = ws.ftheta[row] * g;
                    }
                }
                if i > 0 {
                    for col in 0..dku.ncols() {
                        let g = coeffs[i] * prev_u[i - 1][(2, col)];
                        for row in 0..nx {
                            dku[(row, col)] += ws.ftheta[row] * g;
                        }
                    }
                }
            }
        }
        let h6 = dt / 6.0;
        x_next.copy_from_slice(x);
        for (i, w) in [1.0, 2.0, 2.0, 1.0].iter().enumerate() {
            x_next.axpy(h6 * w, &ws.k[i], 1.0);
        }
        if let Some((a, b)) = sens {
            a.fill_with_identity();
            b.fill(0.0);
            for (i, w) in [1.0, 2.0, 2.0, 1.0].iter().enumerate() {
                let c = h6 * w;
                a.zip_apply(&ws.dk_dx[i], |ai, di| *ai += c * di);
                b.zip_apply(&ws.dk_du[i], |bi, di| *bi += c * di);
            }
        }
    }

    /// Integrate with `substeps` RK4 steps (the kinematic simulator's plant).
    pub fn integrate(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        substeps: usize,
        ws: &mut Rk4Workspace,
    ) -> DVector<f64> {
        let mut cur = DVector::from_column_slice(x);
        let mut next = cur.clone();
        let h = dt / substeps.max(1) as f64;
        for _ in 0..substeps.max(1) {
            self.rk4(cur.as_slice(), u, h, &mut next, None, ws);
            std::mem::swap(&mut cur, &mut next);
        }
        cur
    }
}
