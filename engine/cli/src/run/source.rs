//! Where a run's per-tick parameters come from: a `ParamSource` turns the measured state into the weight
//! matrix and references of the horizon, and says when stages start, the gripper acts, and the job ends.
//! The built-in source reaches an EE target (and optionally comes back); Rhai behaviours are another source.
use nalgebra::{DVector, Isometry3, Translation3};
use wbmpc_core::ocp::{HorizonParams, OrientationError, TaskId, TaskKind, TaskReference, TaskSpec};
use wbmpc_sim::GripperCommand;

/// What a source sees each tick.
#[derive(Clone, Debug)]
pub struct RunObservation {
    pub t: f64,
    pub x: DVector<f64>,
    pub world_from_ee: Isometry3<f64>,
    pub world_joints: Vec<(String, f64)>,
    pub grasped: bool,
    pub contacts: Vec<(String, String)>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum SourceEvent {
    StageStarted {
        name: String,
        t: f64,
    },
    Gripper(GripperCommand),
    /// the job is over; `success` is the source's own verdict
    Finished {
        success: bool,
    },
    /// a one-line diagnostic (script error, rejected reload, ...)
    Diagnostic(String),
    /// this plan version (content hash) is active from `t`
    PlanVersion {
        version: String,
        t: f64,
    },
}

pub trait ParamSource {
    /// the behaviour's name, for metrics
    fn name(&self) -> String;
    /// the tasks the controller is built for
    fn tasks(&self) -> Vec<TaskSpec>;
    /// called once per tick before `sample`
    fn update(&mut self, obs: &RunObservation) -> Vec<SourceEvent>;
    /// fill W and the references for knots k = 0..=N at times t + k dt
    fn sample(
        &mut self,
        obs: &RunObservation,
        dt: f64,
        params: &mut HorizonParams,
    ) -> Result<(), String>;
    /// the name of the stage running now
    fn stage(&self) -> String;
    /// the EE reference at knot 0, if an EE task is active (for error metrics)
    fn ee_reference(&self) -> Option<Isometry3<f64>>;
    /// world obstacles (names of `World::shape_names`) the collision constraints leave out in the stage
    /// running now, where contact is the point (the base blocking a door leaf)
    fn ignored_obstacles(&self) -> &[String] {
        &[]
    }
}

/// Built-in behaviour: reach an EE position target (orientation of the start pose), hold it for
/// `hold_s`, then optionally return to the start EE pose. Q = 10 I4, manipulability weight as given.
pub struct ReachTarget {
    manipulability_weight: f64,
    target: [f64; 3],
    back: bool,
    reach_s: f64,
    start: Option<Isometry3<f64>>,
    current: Option<Isometry3<f64>>,
    stage: &'static str,
    finished: bool,
}

impl ReachTarget {
    pub fn new(target: [f64; 3], back: bool, reach_s: f64, manipulability_weight: f64) -> Self {
        ReachTarget {
            manipulability_weight,
            target,
            back,
            reach_s,
            start: None,
            current: None,
            stage: "reach",
            finished: false,
        }
    }
    fn pose_at(&self, t: f64) -> Isometry3<f64> {
        let start = self.start.expect("started");
        let there = Isometry3::from_parts(
            Translation3::new(self.target[0], self.target[1], self.target[2]),
            start.rotation,
        );
        if self.back && t >= self.reach_s {
            start
        } else {
            there
        }
    }
}

impl ParamSource for ReachTarget {
    fn name(&self) -> String {
        if self.back {
            "reach-and-back".into()
        } else {
            "reach".into()
        }
    }
    fn tasks(&self) -> Vec<TaskSpec> {
        vec![TaskSpec {
            name: "ee_pose".into(),
            kind: TaskKind::EePose {
                orientation: OrientationError::Trace,
            },
            q_diag: vec![10.0; 4],
        }]
    }
    fn update(&mut self, obs: &RunObservation) -> Vec<SourceEvent> {
        let mut ev = Vec::new();
        if self.start.is_none() {
            self.start = Some(obs.world_from_ee);
            ev.push(SourceEvent::StageStarted {
                name: "reach".into(),
                t: obs.t,
            });
        }
        if self.back && self.stage == "reach" && obs.t >= self.reach_s {
            self.stage = "back";
            ev.push(SourceEvent::StageStarted {
                name: "back".into(),
                t: obs.t,
            });
        }
        let end = if self.back {
            2.0 * self.reach_s
        } else {
            self.reach_s
        };
        if !self.finished && obs.t >= end - 1e-9 {
            self.finished = true;
            let err = (obs.world_from_ee.translation.vector
                - self.pose_at(obs.t).translation.vector)
                .norm();
            ev.push(SourceEvent::Finished {
                success: err <= 0.02,
            });
        }
        ev
    }
    fn sample(
        &mut self,
        obs: &RunObservation,
        dt: f64,
        params: &mut HorizonParams,
    ) -> Result<(), String> {
        let n = params.n_knots() - 1;
        for k in 0..=n {
            let pose = self.pose_at(obs.t + k as f64 * dt);
            params.refs[0][k] = TaskReference::Pose(pose);
            params
                .weights
                .set(TaskId(0), k, if k == n { 10.0 } else { 1.0 });
        }
        params
            .manipulability_weight
            .fill(self.manipulability_weight);
        self.current = Some(self.pose_at(obs.t));
        Ok(())
    }
    fn stage(&self) -> String {
        self.stage.to_string()
    }
    fn ee_reference(&self) -> Option<Isometry3<f64>> {
        self.current
    }
}
