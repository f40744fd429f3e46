//! `MpcController`: the RTI solver plus fault handling, producing one command per tick.
//! Order of defence: validate inputs -> solve with limits -> classify the status -> on failure follow the
//! previous solution shifted in time for at most `max_hold_ticks` -> safe stop (decelerate to zero within
//! the acceleration limits; latched until `reset`). The hold-then-stop ladder is `fault::FaultLadder`.
use super::fault::FaultLadder;
pub use super::fault::{brake, ControlMode};
use super::rti::{RtiSolver, RtiTimings};
use crate::collision::Obstacles;
use crate::ocp::{HorizonParams, OcpError};
use crate::qp::QpStatus;
use nalgebra::DVector;

#[derive(Clone, Debug)]
pub struct ControllerSettings {
    /// ticks a failed solve may be bridged by the previous plan before a safe stop; default 10 (0.1 s at 100 Hz)
    pub max_hold_ticks: usize,
    /// control period, s; default 0.01
    pub tick_s: f64,
    /// deceleration limits during a safe stop, per control (rad/s^2 or m/s^2); default 20 for base controls, 5 for joints
    pub stop_decel: Vec<f64>,
    /// SQP iterations at the first tick (a converged start, like the peers' tick-0 NLP solve); default 50
    pub init_iterations: usize,
    /// time constant of the arm's velocity-offset estimate (offset-free MPC), s; 0 = off; default 0.1.
    /// The estimate moves toward the measured minus commanded joint velocities by tick_s / this in each
    /// tick whose parameters ask for it (`HorizonParams::reject_disturbances`); why: docs/tuning.md
    pub disturbance_time_constant_s: f64,
    /// bound of that estimate as a fraction of each joint's velocity limit; default 0.5
    pub disturbance_max_fraction: f64,
}

impl ControllerSettings {
    pub fn for_controls(n_base: usize, nu: usize) -> Self {
        ControllerSettings {
            max_hold_ticks: 10,
            tick_s: 0.01,
            stop_decel: (0..nu)
                .map(|i| if i < n_base { 20.0 } else { 5.0 })
                .collect(),
            init_iterations: 50,
            disturbance_time_constant_s: 0.1,
            disturbance_max_fraction: 0.5,
        }
    }
}

/// What happened in one tick.
#[derive(Clone, Debug)]
pub struct TickReport {
    pub mode: ControlMode,
    /// None when the QP was not attempted (bad input or stopping)
    pub qp_status: Option<QpStatus>,
    pub timings: RtiTimings,
    /// why the tick did not track (bad state, bad parameters), one line
    pub fault: Option<String>,
    pub failed_ticks: usize,
}

pub struct MpcController {
    rti: RtiSolver,
    settings: ControllerSettings,
    u: DVector<f64>,
    x_ref: DVector<f64>,
    /// mode, failed ticks and the braking ramp of the safe stop
    ladder: FaultLadder,
    first: bool,
    /// `prepare` has shifted the plan for the coming tick (a second `prepare` only linearises again)
    shifted: bool,
    /// the result of this tick's `prepare`, until `feedback` uses it
    prepared: Option<Result<(), OcpError>>,
    /// the last `feedback` took a usable step whose damping `finish` adapts
    adapt_pending: bool,
    /// the state measured last tick (for the velocity-offset estimate)
    x_prev: DVector<f64>,
    /// the arm joints' velocity-offset estimate, rad/s
    offset: DVector<f64>,
}

impl MpcController {
    pub fn new(rti: RtiSolver, settings: ControllerSettings) -> Self {
        let d = rti.ocp().dims().clone();
        let ladder = FaultLadder::new(
            settings.max_hold_ticks,
            settings.stop_decel.clone(),
            settings.tick_s,
        );
        MpcController {
            rti,
            settings,
            u: DVector::zeros(d.nu),
            x_ref: DVector::zeros(d.nx),
            ladder,
            first: true,
            shifted: false,
            prepared: None,
            adapt_pending: false,
            x_prev: DVector::zeros(d.nx),
            offset: DVector::zeros(d.nx - 3),
        }
    }
    pub fn rti(&self) -> &RtiSolver {
        &self.rti
    }
    pub fn rti_mut(&mut self) -> &mut RtiSolver {
        &mut self.rti
    }
    pub fn mode(&self) -> ControlMode {
        self.ladder.mode()
    }
    /// The arm joints' velocity-offset estimate (measured minus commanded joint velocity), rad/s.
    pub fn velocity_offset(&self) -> &DVector<f64> {
        &self.offset
    }
    /// The command of the last tick: control u_0 and the state predicted one tick ahead.
    pub fn command(&self) -> (&DVector<f64>, &DVector<f64>) {
        (&self.u, &self.x_ref)
    }

    /// Start over from `x0` (clears a latched stop).
    pub fn reset(&mut self, x0: &DVector<f64>) {
        self.rti.reset(x0);
        self.u.fill(0.0);
        self.x_ref.copy_from(x0);
        self.ladder.reset();
        self.first = true;
        self.shifted = false;
        self.prepared = None;
        self.adapt_pending = false;
        self.clear_offset();
    }

    /// One control tick at measured state `x_meas` with this tick's parameters: `prepare`, then
    /// `feedback` (for hosts that do not overlap the preparation with the wait for the measurement).
    pub fn tick(
        &mut self,
        x_meas: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> TickReport {
        self.prepare(params, obstacles);
        let mut report = self.feedback(x_meas, params, obstacles);
        self.finish(params);
        report.timings = self.rti.timings();
        report
    }

    /// The RTI preparation, before the measurement arrives: shift the plan by one tick and linearise
    /// around it with `params`; the QP is then ready but for its initial state. Calling it again in the
    /// same tick (new parameters after a stage switch) linearises again without shifting twice. A
    /// no-op before the first measurement and while stopping.
    pub fn prepare(&mut self, params: &HorizonParams, obstacles: &Obstacles) {
        self.prepared = None;
        if self.first || self.ladder.is_stopping() || !self.rti.is_initialized() {
            return;
        }
        if !self.shifted {
            self.shifted = true;
            let fraction = self.settings.tick_s / self.rti.ocp().settings().dt;
            self.rti.shift(fraction);
            self.rti.ocp_mut().set_previous_control(Some(&self.u));
        }
        // a stage without the estimate predicts without it, also when it starts at a late preparation
        if !params.reject_disturbances && self.offset.iter().any(|v| *v != 0.0) {
            self.clear_offset();
        }
        self.prepared = Some(self.rti.prepare(params, obstacles));
    }

    /// The RTI feedback, once the measurement is there: solve the prepared QP at the measured state and
    /// take the command (or bridge a failure). Runs the whole preparation itself when `prepare` was not
    /// called for this tick (the first tick: an SQP to convergence at the measured state).
    pub fn feedback(
        &mut self,
        x_meas: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> TickReport {
        if self.ladder.is_stopping() {
            self.decelerate(x_meas);
            return TickReport {
                mode: self.ladder.mode(),
                qp_status: None,
                timings: RtiTimings::default(),
                fault: None,
                failed_ticks: self.ladder.failed_ticks(),
            };
        }
        // a state of the wrong length is refused below (validate_state); it must not reach the estimate
        let shape_ok = x_meas.len() == self.x_prev.len();
        if !self.first && params.reject_disturbances && shape_ok {
            // the last tick applied a plan's command (tracking or holding): estimate from it; the
            // predictions use it from the next preparation on
            self.estimate_offset(x_meas);
        }
        if shape_ok {
            self.x_prev.copy_from(x_meas);
        }
        if !self.rti.is_initialized() {
            if let Err(e) = self.rti.ocp().validate_state(x_meas) {
                return self.fail(x_meas, None, Some(e));
            }
            self.rti.reset(x_meas);
        }
        if !self.first && self.prepared.is_none() {
            // the host skipped `prepare` this tick (or it could not linearise yet): do it now
            self.prepare(params, obstacles);
        }
        let result = if self.first {
            self.rti.ocp_mut().set_previous_control(None);
            let iterations = self.settings.init_iterations.max(1);
            self.rti
                .converge(x_meas, params, obstacles, iterations, 1e-4)
                .map(|(_, s)| s)
        } else {
            match self.prepared.take() {
                Some(Ok(())) => self.rti.feedback(x_meas),
                Some(Err(e)) => Err(e),
                None => unreachable!("prepared above"),
            }
        };
        // the damping of a converged first tick is already adapted
        self.adapt_pending = !self.first && result.as_ref().is_ok_and(|s| s.is_usable());
        self.shifted = false;
        self.first = false;
        match result {
            Err(e) => self.fail(x_meas, None, Some(e)),
            Ok(status) if status.is_usable() => {
                self.ladder.track();
                self.take_command_from_plan();
                TickReport {
                    mode: self.ladder.mode(),
                    qp_status: Some(status),
                    timings: self.rti.timings(),
                    fault: None,
                    failed_ticks: 0,
                }
            }
            Ok(status) => self.fail(x_meas, Some(status), None),
        }
    }

    /// After the command has gone out, with the same `params` as this tick's `prepare`: adapt the
    /// Levenberg-Marquardt term for the next linearisation from how well the QP predicted the cost of
    /// the new plan (`RtiSolver::adapt_damping`). Not part of the measurement-to-command latency.
    pub fn finish(&mut self, params: &HorizonParams) {
        if std::mem::take(&mut self.adapt_pending) {
            self.rti.adapt_damping(params);
        }
    }

    /// Move the arm's velocity-offset estimate toward the joint velocities measured over the last tick
    /// minus the command applied in it (ControllerSettings::disturbance_time_constant_s).
    fn estimate_offset(&mut self, x_meas: &DVector<f64>) {
        let tau = self.settings.disturbance_time_constant_s;
        if tau.is_nan() || tau <= 0.0 {
            return; // off (0), or not a number
        }
        let tick = self.settings.tick_s;
        let gain = (tick / tau).min(1.0);
        let nb = self.u.len() - self.offset.len();
        let u_max = self.rti.ocp().u_max();
        for j in 0..self.offset.len() {
            let seen = (x_meas[3 + j] - self.x_prev[3 + j]) / tick;
            if !seen.is_finite() {
                continue; // a bad measurement is refused by the solve; it must not stick in here
            }
            let innovation = seen - self.u[nb + j] - self.offset[j];
            let bound = self.settings.disturbance_max_fraction * u_max[nb + j];
            if bound.is_nan() || bound <= 0.0 {
                continue; // a fraction of 0 (or not a number) keeps the estimate off
            }
            self.offset[j] = (self.offset[j] + gain * innovation).clamp(-bound, bound);
        }
        self.rti
            .ocp_mut()
            .set_arm_velocity_offset(self.offset.as_slice());
    }

    /// Zero the velocity-offset estimate and the predictions' copy of it.
    fn clear_offset(&mut self) {
        self.offset.fill(0.0);
        self.rti
            .ocp_mut()
            .set_arm_velocity_offset(self.offset.as_slice());
    }

    fn take_command_from_plan(&mut self) {
        let traj = self.rti.trajectory();
        let u_max = self.rti.ocp().u_max();
        for ((u, plan), max) in self.u.iter_mut().zip(traj.u[0].iter()).zip(u_max) {
            *u = plan.clamp(-max, *max);
        }
        // the state predicted at the end of this tick: linear between x_0 and x_1
        let a = (self.settings.tick_s / self.rti.ocp().settings().dt).min(1.0);
        self.x_ref.copy_from(&traj.x[0]);
        self.x_ref *= 1.0 - a;
        self.x_ref.axpy(a, &traj.x[1], 1.0);
    }

    fn fail(
        &mut self,
        x_meas: &DVector<f64>,
        status: Option<QpStatus>,
        fault: Option<OcpError>,
    ) -> TickReport {
        if self.ladder.fail(self.rti.is_initialized()) {
            // follow the previous solution, already shifted to this tick
            self.take_command_from_plan();
        } else {
            self.decelerate(x_meas);
        }
        TickReport {
            mode: self.ladder.mode(),
            qp_status: status,
            timings: self.rti.timings(),
            fault: fault.map(|e| e.to_string()),
            failed_ticks: self.ladder.failed_ticks(),
        }
    }

    /// Bring every control toward zero within the deceleration limits; hold the arm where it is.
    fn decelerate(&mut self, x_meas: &DVector<f64>) {
        self.ladder.stop(&mut self.u);
        if x_meas.iter().all(|v| v.is_finite()) {
            self.x_ref.copy_from(x_meas);
        }
    }
}
