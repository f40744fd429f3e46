//! The controllers a run can use, behind one trait: the whole-body MPC (`wbmpc`) and the
//! IK-based WBC baseline (`ik-wbc`).
use nalgebra::DVector;
use wbmpc_core::ik_wbc::IkWbcController;
use wbmpc_core::ocp::{DistanceField, HorizonParams, Trajectory};
use wbmpc_core::solver::{MpcController, TickReport};

pub trait WholeBodyController {
    /// "wbmpc" or "ik-wbc"
    fn name(&self) -> &'static str;
    fn tick(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        field: &dyn DistanceField,
    ) -> TickReport;
    /// control u and the state predicted one tick ahead (joint position references for the sim)
    fn command(&self) -> (&DVector<f64>, &DVector<f64>);
    /// the predicted horizon, for controllers that have one
    fn predicted(&self) -> Option<&Trajectory>;
    fn task_costs(&self) -> &[f64];
    /// the OCP QP of the last tick and the backend's name, for controllers that solve one (QP dumps)
    fn last_qp(&self) -> Option<(&wbmpc_core::solver::OcpQp, &'static str)> {
        None
    }
}

impl WholeBodyController for MpcController {
    fn name(&self) -> &'static str {
        "wbmpc"
    }
    fn tick(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        field: &dyn DistanceField,
    ) -> TickReport {
        MpcController::tick(self, x, params, field)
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
    fn last_qp(&self) -> Option<(&wbmpc_core::solver::OcpQp, &'static str)> {
        Some((self.rti().qp(), self.rti().backend_name()))
    }
}

impl WholeBodyController for IkWbcController {
    fn name(&self) -> &'static str {
        "ik-wbc"
    }
    fn tick(
        &mut self,
        x: &DVector<f64>,
        params: &HorizonParams,
        field: &dyn DistanceField,
    ) -> TickReport {
        IkWbcController::tick(self, x, params, field)
    }
    fn command(&self) -> (&DVector<f64>, &DVector<f64>) {
        IkWbcController::command(self)
    }
    /// the baseline is myopic: no horizon
    fn predicted(&self) -> Option<&Trajectory> {
        None
    }
    fn task_costs(&self) -> &[f64] {
        IkWbcController::task_costs(self)
    }
}
