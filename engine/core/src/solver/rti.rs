//! Real-time iteration SQP (paper III.F): one Gauss-Newton QP per control tick, split into `prepare`
//! (linearise around the shifted previous solution, before the new state arrives) and `feedback`
//! (insert the measured x0, solve the QP, take the full step), then `adapt_damping` (compare the cost
//! of the new plan with the QP's prediction and adapt the Levenberg-Marquardt term).
use crate::collision::Obstacles;
use crate::ocp::{HorizonParams, Ocp, OcpError, Trajectory};
use crate::qp::{OcpQp, OcpQpSolution, QpBackend, QpStatus};
use nalgebra::DVector;
use std::time::Instant;

/// Timings and counters of the last RTI iteration.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RtiTimings {
    pub prepare_s: f64,
    pub qp_s: f64,
    /// `adapt_damping`: the cost of the new plan (0 with fixed damping)
    pub damping_s: f64,
    pub qp_iterations: usize,
    /// the QP was primal infeasible with hard collision rows and was solved again with soft ones
    /// (`qp_s` and `qp_iterations` count both solves)
    pub softened: bool,
    /// the Levenberg-Marquardt term of the next linearisation
    pub lm_damping: f64,
}

pub struct RtiSolver {
    ocp: Ocp,
    qp: OcpQp,
    step: OcpQpSolution,
    backend: Box<dyn QpBackend>,
    traj: Trajectory,
    initialized: bool,
    prepared: bool,
    /// the last `feedback` took its step (what `adapt_damping` judges)
    stepped: bool,
    timings: RtiTimings,
}

impl RtiSolver {
    pub fn new(ocp: Ocp, backend: Box<dyn QpBackend>) -> Self {
        let dims = ocp.dims().clone();
        let x0 = DVector::zeros(dims.nx);
        let mut qp = OcpQp::zeros(dims.clone());
        qp.sparsity = ocp.qp_sparsity();
        RtiSolver {
            qp,
            step: OcpQpSolution::zeros(&dims),
            traj: Trajectory::constant(&x0, dims.n, dims.nu),
            ocp,
            backend,
            initialized: false,
            prepared: false,
            stepped: false,
            timings: RtiTimings::default(),
        }
    }

    pub fn ocp(&self) -> &Ocp {
        &self.ocp
    }
    pub fn ocp_mut(&mut self) -> &mut Ocp {
        &mut self.ocp
    }
    pub fn backend_name(&self) -> &'static str {
        self.backend.name()
    }
    /// The current solution (after `feedback`) or linearisation point (after `prepare`).
    pub fn trajectory(&self) -> &Trajectory {
        &self.traj
    }
    /// The QP of the last `prepare`/`feedback` (for dumps).
    pub fn qp(&self) -> &OcpQp {
        &self.qp
    }
    /// The QP solution of the last `feedback` (a step from the linearisation point).
    pub fn step(&self) -> &OcpQpSolution {
        &self.step
    }
    pub fn timings(&self) -> RtiTimings {
        self.timings
    }
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Start from x_k = x0, u = 0.
    pub fn reset(&mut self, x0: &DVector<f64>) {
        let d = self.ocp.dims();
        self.traj = Trajectory::constant(x0, d.n, d.nu);
        self.initialized = true;
        self.prepared = false;
        self.stepped = false;
        self.ocp.reset_lm_damping();
    }

    /// Replace the trajectory (e.g. a held plan) used as the next linearisation point.
    pub fn set_trajectory(&mut self, traj: &Trajectory) {
        self.traj
            .x
            .iter_mut()
            .zip(&traj.x)
            .for_each(|(a, b)| a.copy_from(b));
        self.traj
            .u
            .iter_mut()
            .zip(&traj.u)
            .for_each(|(a, b)| a.copy_from(b));
        self.initialized = true;
    }

    /// Advance the solution by `fraction` of one shooting interval (tick / dt; 1 in the reference scenario,
    /// 0.1 at 100 Hz with dt = 0.1 s). Call once per tick, before `prepare`.
    /// The QP's multipliers move with it, so the next warm start finds each at its own knot.
    pub fn shift(&mut self, fraction: f64) {
        self.traj.shift_by(fraction);
        self.step.shift_by(fraction);
    }

    /// Linearise around the current trajectory with this tick's parameters.
    pub fn prepare(
        &mut self,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> Result<(), OcpError> {
        let start = Instant::now();
        self.ocp.validate_params(params)?;
        self.ocp
            .linearize(&self.traj, params, obstacles, &mut self.qp);
        self.prepared = true;
        self.timings.prepare_s = start.elapsed().as_secs_f64();
        Ok(())
    }

    /// Insert the measured state, solve the QP, and on success take the full step. Returns the QP status;
    /// on a status that is not usable the trajectory is left as it was.
    pub fn feedback(&mut self, x_meas: &DVector<f64>) -> Result<QpStatus, OcpError> {
        self.ocp.validate_state(x_meas)?;
        if !self.initialized {
            self.reset(x_meas);
        }
        assert!(self.prepared, "RtiSolver::feedback called without prepare");
        self.prepared = false;
        self.stepped = false;
        self.timings.damping_s = 0.0;
        self.qp.x0.copy_from(x_meas);
        self.qp.x0 -= &self.traj.x[0];
        // theta is unbounded: keep the step small when the measured heading wrapped around
        self.qp.x0[2] = crate::ocp::residuals::wrap_angle(self.qp.x0[2]);
        let start = Instant::now();
        let mut status = self.backend.solve(&self.qp, &mut self.step);
        let mut iterations = self.step.iterations;
        self.timings.softened = false;
        if status == QpStatus::PrimalInfeasible && self.soften_collision_rows() {
            // no step keeps every collision margin: the one that violates them least, at the cost
            // of `OcpSettings::collision_penalty` per metre
            status = self.backend.solve(&self.qp, &mut self.step);
            iterations += self.step.iterations;
            self.timings.softened = true;
        }
        self.timings.qp_s = start.elapsed().as_secs_f64();
        self.timings.qp_iterations = iterations;
        if status.is_usable() && self.step_is_finite() {
            for (x, dx) in self.traj.x.iter_mut().zip(&self.step.x) {
                *x += dx;
            }
            for (u, du) in self.traj.u.iter_mut().zip(&self.step.u) {
                *u += du;
            }
            self.stepped = true;
            Ok(status)
        } else if status.is_usable() {
            Ok(QpStatus::NumericalError)
        } else {
            Ok(status)
        }
    }

    /// After a `feedback` that took its step, with the same `params` as its `prepare`: evaluate the
    /// cost of the new plan, compare it with the cost the QP's Gauss-Newton model predicted (its
    /// objective without the Levenberg-Marquardt term) and adapt that term for the next linearisation
    /// (`Ocp::adapt_lm_damping`). A no-op with fixed damping (`lm_damping_max == lm_damping`).
    pub fn adapt_damping(&mut self, params: &HorizonParams) {
        self.timings.damping_s = 0.0;
        let s = self.ocp.settings();
        if !self.stepped || s.lm_damping_max <= s.lm_damping {
            self.timings.lm_damping = self.ocp.lm_damping();
            return;
        }
        let start = Instant::now();
        let before = self.ocp.linearized_cost();
        let lm = self.ocp.lm_damping();
        let step_sq: f64 = self
            .step
            .x
            .iter()
            .chain(self.step.u.iter())
            .map(|v| v.norm_squared())
            .sum();
        let predicted = before + self.qp.objective(&self.step) - lm * step_sq;
        let after = self.ocp.cost(&self.traj, params);
        let change = (predicted - before).abs().max(1e-9 * (1.0 + before.abs()));
        self.timings.lm_damping = self
            .ocp
            .adapt_lm_damping((after - predicted).abs() / change);
        self.timings.damping_s = start.elapsed().as_secs_f64();
    }

    /// Full SQP at a fixed measured state, adapting the damping as the RTI does (a Levenberg-Marquardt
    /// SQP; why: docs/tuning.md): repeat prepare + feedback until the step is below `tol`
    /// (max-norm) or `max_iter` iterations. Used to initialise the first tick (the peers start from a
    /// converged NLP solution too); returns the iterations taken and the last status.
    pub fn converge(
        &mut self,
        x_meas: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
        max_iter: usize,
        tol: f64,
    ) -> Result<(usize, QpStatus), OcpError> {
        let mut status = QpStatus::Solved;
        for it in 1..=max_iter {
            self.prepare(params, obstacles)?;
            status = self.feedback(x_meas)?;
            if !status.is_usable() {
                return Ok((it, status));
            }
            self.adapt_damping(params);
            let step = self
                .step
                .x
                .iter()
                .chain(self.step.u.iter())
                .map(|v| v.amax())
                .fold(0.0, f64::max);
            if step < tol {
                return Ok((it, status));
            }
        }
        Ok((max_iter, status))
    }

    /// Make every collision row of the QP soft (`OcpSettings::collision_penalty`; the OCP's general
    /// rows are its collision rows); false when the penalty is 0 or no row is in use. The next
    /// `prepare` makes them hard again.
    fn soften_collision_rows(&mut self) -> bool {
        let rho = self.ocp.settings().collision_penalty;
        let mut any = false;
        if rho > 0.0 {
            for (p, lb) in self.qp.g_penalty.iter_mut().zip(&self.qp.g_lb) {
                for (pi, l) in p.iter_mut().zip(lb.iter()) {
                    if l.is_finite() {
                        *pi = rho;
                        any = true;
                    }
                }
            }
        }
        any
    }

    fn step_is_finite(&self) -> bool {
        self.step
            .x
            .iter()
            .chain(self.step.u.iter())
            .all(|v| v.iter().all(|e| e.is_finite()))
    }
}
