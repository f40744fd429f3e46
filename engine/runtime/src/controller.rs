//! `Controller`: the whole-body controllers a session can run, behind one trait: the MPC (RTI-SQP,
//! prepared before the measurement) and the IK-WBC baseline (no horizon: all its work comes after the
//! measurement).
use nalgebra::DVector;
use wbmpc_core::collision::Obstacles;
use wbmpc_core::ik_wbc::IkWbcController;
use wbmpc_core::ocp::{HorizonParams, Trajectory};
use wbmpc_core::qp::OcpQp;
use wbmpc_core::solver::{MpcController, TickReport};

pub trait Controller: Send {
    /// "wbmpc" or "ik-wbc"
    fn name(&self) -> &'static str;
    /// Work that needs no measurement, done before it arrives (the MPC linearises around its shifted
    /// plan). Called again in the same tick when the parameters change after the measurement (a stage
    /// switch), it must not advance the plan twice.
    fn prepare(&mut self, params: &HorizonParams, obstacles: &Obstacles);
    /// The measured state is here: compute this tick's command.
    fn feedback(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> TickReport;
    /// After the command has gone out, with this tick's parameters (the MPC adapts its damping).
    fn finish(&mut self, _params: &HorizonParams) {}
    /// control u and the state predicted one tick ahead (joint position references for the robot)
    fn command(&self) -> (&DVector<f64>, &DVector<f64>);
    /// the predicted horizon, for controllers that have one
    fn predicted(&self) -> Option<&Trajectory>;
    fn task_costs(&self) -> &[f64];
    /// the Levenberg-Marquardt term of the last linearisation (0 without one)
    fn lm_damping(&self) -> f64 {
        0.0
    }
    /// the QP of the last tick and the backend's name, for controllers that solve one (QP dumps)
    fn last_qp(&self) -> Option<(&OcpQp, &'static str)> {
        None
    }
}

impl Controller for MpcController {
    fn name(&self) -> &'static str {
        "wbmpc"
    }
    fn prepare(&mut self, params: &HorizonParams, obstacles: &Obstacles) {
        MpcController::prepare(self, params, obstacles)
    }
    fn feedback(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> TickReport {
        MpcController::feedback(self, x, params, obstacles)
    }
    fn finish(&mut self, params: &HorizonParams) {
        MpcController::finish(self, params)
    }
    fn command(&self) -> (&DVector<f64>, &DVector<f64>) {
        MpcController::command(self)
    }
    fn predicted(&self) -> Option<&Trajectory> {
        Some(self.rti().trajectory())
    }
    fn task_costs(&self) -> &[f64] {
        self.rti().ocp().task_costs()
    }
    fn lm_damping(&self) -> f64 {
        self.rti().ocp().lm_damping()
    }
    fn last_qp(&self) -> Option<(&OcpQp, &'static str)> {
        Some((self.rti().qp(), self.rti().backend_name()))
    }
}

impl Controller for IkWbcController {
    fn name(&self) -> &'static str {
        "ik-wbc"
    }
    /// the baseline is myopic: nothing to prepare
    fn prepare(&mut self, _params: &HorizonParams, _obstacles: &Obstacles) {}
    fn feedback(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        obstacles: &Obstacles,
    ) -> TickReport {
        IkWbcController::tick(self, x, params, obstacles)
    }
    fn command(&self) -> (&DVector<f64>, &DVector<f64>) {
        IkWbcController::command(self)
    }
    fn predicted(&self) -> Option<&Trajectory> {
        None
    }
    fn task_costs(&self) -> &[f64] {
        IkWbcController::task_costs(self)
    }
}
