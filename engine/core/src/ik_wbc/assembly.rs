//! The QP assembly: each tick, the tasks at knot 0 become least-squares terms in u, the manipulability
//! and base-heading terms linear ones, and the joint-limit and collision velocity dampers bounds and
//! rows of the QP (the formulation is in the module doc of `ik_wbc`).
use super::{IkWbcController, IkWbcSettings};
use crate::collision::Obstacles;
use crate::ocp::residuals::{evaluate, KnotKinematics};
use crate::ocp::{HorizonParams, OcpError, TaskKind};
use nalgebra::DVector;

/// Haviland's error-adaptive task stiffness (his slack cost 1/e): max(1, e_s / |e|), capped. Near the
/// target a state task grows stiffer, so the linear manipulability and heading terms cannot hold the EE
/// at a steady offset; far away it is 1 and the weights are the MPC's.
pub fn task_stiffening(error_norm: f64, s: &IkWbcSettings) -> f64 {
    if s.task_stiffening_error_m <= 0.0 {
        return 1.0;
    }
    (s.task_stiffening_error_m / error_norm.max(1e-12)).clamp(1.0, s.task_stiffening_max)
}

impl IkWbcController {
    /// Fill G = d f / d u at `x` (f is linear in u: column j is f(x, e_j)).
    fn fill_control_map(&mut self, x: &[f64]) {
        for j in 0..self.unit_u.len() {
            self.unit_u.fill(0.0);
            self.unit_u[j] = 1.0;
            self.model.f(x, self.unit_u.as_slice(), &mut self.xdot);
            self.g_mat.set_column(j, &self.xdot);
        }
    }

    /// Assemble the QP for state `x` (already validated) and this tick's parameters.
    pub(super) fn assemble(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) {
        let xs = x.as_slice();
        let (nu, nc) = (self.qp.nu, self.qp.nc);
        let nb = self.model.base().n_controls();
        self.qp.h.fill(0.0);
        self.qp.g.fill(0.0);
        self.fill_control_map(xs);
        let s = &self.settings;
        let world_from_ee = self.model.ee_jacobian(xs, &mut self.kin, &mut self.ee_jac);
        let mut ee_active = false;
        // tasks: w ||M u + o||^2_Q with M = J G, o = k e (state tasks) or M = J_u, o = e(x, 0) (control tasks)
        for (i, task) in self.tasks.iter().enumerate() {
            self.task_costs[i] = 0.0;
            let w = params.weights.get(crate::ocp::TaskId(i), 0);
            if w == 0.0 {
                continue;
            }
            ee_active |= matches!(task.kind, TaskKind::EePose { .. } | TaskKind::EePosition);
            let kin = KnotKinematics {
                x: xs,
                u: Some(self.zero_u.as_slice()),
                world_from_ee: &world_from_ee,
                ee_jacobian: &self.ee_jac,
                n_base_u: nb,
            };
            let block = &mut self.blocks[i];
            evaluate(&task.kind, &params.refs[i][0], &kin, block);
            let (map, off) = (&mut self.rate_maps[i], &mut self.offsets[i]);
            let mut stiffening = 1.0;
            if matches!(task.kind, TaskKind::WheelVelocity) {
                map.copy_from(&block.ju);
                off.copy_from(&block.e);
            } else {
                block.jx.mul_to(&self.g_mat, map);
                off.copy_from(&block.e);
                stiffening = task_stiffening(off.norm(), s);
                let norm = off.norm() * s.task_gain;
                let scale = if norm > s.task_rate_max {
                    s.task_rate_max / norm
                } else {
                    1.0
                };
                *off *= s.task_gain * scale;
            }
            for (c, &qc) in task.q_diag.iter().enumerate() {
                if w * qc == 0.0 {
                    continue;
                }
                let e = block.e[c];
                self.task_costs[i] += w * qc * e * e;
                let sc = w * qc * stiffening;
                self.lin_row.copy_from(&map.row(c).transpose());
                let o = off[c];
                let mut huu = self.qp.h.view_mut((0, 0), (nu, nu));
                huu.ger(2.0 * sc, &self.lin_row, &self.lin_row, 1.0);
                let mut gu = self.qp.g.rows_mut(0, nu);
                gu.axpy(2.0 * sc * o, &self.lin_row, 1.0);
            }
        }
        for i in 0..nu {
            self.qp.h[(i, i)] += 2.0 * s.control_cost[i];
        }
        // Haviland's base orientation term: reward turning toward the EE (bearing in the base frame)
        if ee_active && s.base_heading_gain > 0.0 {
            let base_from_ee =
                self.kin.base_from_link[self.model.ee_frame().0] * self.model.link_from_ee();
            let p = base_from_ee.translation.vector;
            let bearing = p.y.atan2(p.x);
            for j in 0..nu {
                self.qp.g[j] -= s.base_heading_gain * bearing * self.g_mat[(2, j)];
            }
        }
        // manipulability: ascend m along its gradient (Haviland's -J_m^T qdot)
        let wm = params.manipulability_weight[0] * s.manipulability_gain;
        let m = self.model.manipulability_gradient(
            &xs[3..],
            s.manipulability_eps,
            &mut self.kin,
            &mut self.manip_grad,
        );
        self.last_manipulability = m;
        if wm > 0.0 && m > 0.0 {
            let scale = wm / (m * m);
            for j in 0..self.manip_grad.len() {
                self.qp.g[nb + j] -= scale * self.manip_grad[j];
            }
        }
        // bounds with joint-limit velocity dampers
        let (rho_i, rho_s, xi) = (s.joint_influence_rad, s.joint_stop_rad, s.joint_damper_gain);
        for i in 0..nu {
            let (mut lb, mut ub) = (-self.u_max[i], self.u_max[i]);
            if i >= nb {
                let j = i - nb;
                let q = xs[3 + j];
                let to_lo = q - self.q_lo[j];
                if to_lo < rho_i {
                    lb = lb.max(-xi * (to_lo - rho_s) / (rho_i - rho_s));
                }
                let to_hi = self.q_hi[j] - q;
                if to_hi < rho_i {
                    ub = ub.min(xi * (to_hi - rho_s) / (rho_i - rho_s));
                }
                // past the stop distance the damper pushes back; keep an interior for the solver
                let half = 0.5 * self.u_max[i];
                lb = lb.min(half);
                ub = ub.max(-half);
                if lb > ub {
                    let mid = 0.5 * (lb + ub);
                    lb = mid - 1e-6;
                    ub = mid + 1e-6;
                }
            }
            self.qp.b[i] = ub;
            self.qp.b[nu + i] = -lb;
        }
        // collision rows: d_dot + s >= -xi_c (d - margin - d_s) / (d_i - d_s), with d_dot = grad^T G u
        // (ee_jacobian and manipulability_gradient left the forward kinematics of q in self.kin)
        let (d_i, d_s, xi_c) = (
            s.collision_influence_m,
            s.collision_stop_m,
            s.collision_damper_gain,
        );
        let rows = self.collision_rows.evaluate(
            &self.model,
            &s.collision,
            xs,
            &self.kin,
            obstacles,
            d_i + s.collision.max_margin(),
        );
        for c in 0..nc {
            let row = 2 * nu + c;
            for j in 0..nu {
                self.qp.a[(row, j)] = 0.0;
            }
            self.qp.b[row] = 1.0;
            self.qp.b[2 * nu + nc + c] = 0.0;
            self.qp.h[(nu + c, nu + c)] = 2.0 * s.slack_quadratic;
            self.qp.g[nu + c] = s.slack_linear;
            let Some(r) = rows.get(c) else {
                continue;
            };
            let clearance = r.distance - s.collision.margin_for(r.pair);
            for j in 0..nu {
                let mut v = 0.0;
                for k in 0..self.g_mat.nrows() {
                    v += r.gradient[k] * self.g_mat[(k, j)];
                }
                self.qp.a[(row, j)] = -v;
            }
            // the damper stops an approach at d_s; a pair already closer than d_s (a self pair that
            // sits close at rest: the Panda's links 2 and 4 at 15 mm in its ready pose) may stay but
            // not come closer, and only a pair inside the margin is pushed apart
            let lo = if clearance >= d_s {
                -xi_c * (clearance - d_s) / (d_i - d_s)
            } else if clearance >= 0.0 {
                0.0
            } else {
                -xi_c * clearance / (d_i - d_s)
            };
            self.qp.b[row] = -lo;
        }
    }

    /// The assembled objective 1/2 z^T H z + g^T z at z = (u, 0) and its gradient in u (for tests).
    pub fn qp_objective(&self, u: &DVector<f64>) -> (f64, DVector<f64>) {
        let nu = self.qp.nu;
        let h = self.qp.h.view((0, 0), (nu, nu));
        let g = self.qp.g.rows(0, nu);
        let hu = h * u;
        (0.5 * u.dot(&hu) + g.dot(u), hu + g)
    }

    /// Assemble the QP at `x` without solving (for tests and dumps).
    pub fn assemble_only(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> Result<(), OcpError> {
        self.validate_state(x)?;
        self.validate_params(params)?;
        self.assemble(x, params, obstacles);
        Ok(())
    }
}
