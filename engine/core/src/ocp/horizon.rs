//! `HorizonParams`: everything that changes from tick to tick in the OCP, sampled from a plan
//! (weights W[i, k] and one reference per task and knot), preallocated and overwritten in place.
use super::tasks::{TaskReference, TaskSpec};
use super::weights::WeightMatrix;

#[derive(Clone, Debug)]
pub struct HorizonParams {
    /// W[i, k], k = 0..=N; the terminal knot N uses column N
    pub weights: WeightMatrix,
    /// refs[i][k]: reference of task i at knot k (time t + k dt)
    pub refs: Vec<Vec<TaskReference>>,
    /// weight of the manipulability term 1/m(q) per knot (0 = off)
    pub manipulability_weight: Vec<f64>,
    /// this tick (knot 0): the MPC estimates and compensates velocity offsets of the arm joints
    /// (`ControllerSettings::disturbance_time_constant_s`); off where the arm pushes against a
    /// constraint on purpose (a grasped handle, a leaf), where an estimate would only wind up
    pub reject_disturbances: bool,
}

impl HorizonParams {
    /// Zero weights, and for each task a placeholder reference of the right variant.
    pub fn new(
        tasks: &[TaskSpec],
        n_knots: usize,
        placeholder: impl Fn(&TaskSpec) -> TaskReference,
    ) -> Self {
        HorizonParams {
            weights: WeightMatrix::zeros(tasks.len(), n_knots),
            refs: tasks
                .iter()
                .map(|t| vec![placeholder(t); n_knots])
                .collect(),
            manipulability_weight: vec![0.0; n_knots],
            reject_disturbances: false,
        }
    }
    pub fn n_knots(&self) -> usize {
        self.weights.n_knots()
    }
}
