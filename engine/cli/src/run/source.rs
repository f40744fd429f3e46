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

/// Built-in behaviour: reach an EE position target (orientation of the start pose), hold it until
/// `reach_s`, then optionally return to the start EE pose. Q = 10 I4, manipulability weight as given.
/// With `speed_mps` > 0 the EE position reference moves along the straight line from the start EE
/// position to the target (and back) at that speed and then holds; with 0 it is a step to the target.
pub struct ReachTarget {
    manipulability_weight: f64,
    target: [f64; 3],
    back: bool,
    reach_s: f64,
    speed_mps: f64,
    start: Option<Isometry3<f64>>,
    /// time of the first tick (where the reach leg's reference begins)
    t_start: f64,
    current: Option<Isometry3<f64>>,
    stage: &'static str,
    finished: bool,
}

impl ReachTarget {
    /// `speed_mps`: speed of the EE reference along its line, m/s (0 = a step to the target)
    pub fn new(
        target: [f64; 3],
        back: bool,
        reach_s: f64,
        speed_mps: f64,
        manipulability_weight: f64,
    ) -> Self {
        ReachTarget {
            manipulability_weight,
            target,
            back,
            reach_s,
            speed_mps,
            start: None,
            t_start: 0.0,
            current: None,
            stage: "reach",
            finished: false,
        }
    }
    /// Where the leg running at `t` goes (the target, or the start EE pose on the way back).
    fn goal_at(&self, t: f64) -> Isometry3<f64> {
        let start = self.start.expect("started");
        if self.back && t >= self.reach_s {
            start
        } else {
            Isometry3::from_parts(
                Translation3::new(self.target[0], self.target[1], self.target[2]),
                start.rotation,
            )
        }
    }
    /// The EE reference at `t`: the goal itself (a step), or the point `speed_mps` (t - t_leg) along
    /// the straight line from where the leg began.
    fn pose_at(&self, t: f64) -> Isometry3<f64> {
        let goal = self.goal_at(t);
        if self.speed_mps <= 0.0 {
            return goal;
        }
        let (from, t0) = if self.back && t >= self.reach_s {
            (self.pose_at(self.reach_s - 1e-9), self.reach_s)
        } else {
            (self.start.expect("started"), self.t_start)
        };
        let d = goal.translation.vector - from.translation.vector;
        let len = d.norm();
        let a = if len <= 1e-9 {
            1.0
        } else {
            (self.speed_mps * (t - t0) / len).clamp(0.0, 1.0)
        };
        Isometry3::from_parts(
            Translation3::from(from.translation.vector + a * d),
            goal.rotation,
        )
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
            self.t_start = obs.t;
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
                - self.goal_at(obs.t).translation.vector)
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn started(back: bool, speed: f64) -> ReachTarget {
        let mut r = ReachTarget::new([1.0, 0.0, 0.6], back, 10.0, speed, 0.01);
        r.start = Some(Isometry3::from_parts(
            Translation3::new(-1.0, 0.0, 0.6),
            UnitQuaternion::from_euler_angles(3.0, 0.1, 0.2),
        ));
        r
    }

    #[test]
    fn reference_moves_along_the_line_at_the_speed_then_holds() {
        let r = started(true, 0.5);
        let start = r.start.unwrap();
        let x = |t: f64| r.pose_at(t).translation.vector.x;
        assert!((x(0.0) + 1.0).abs() < 1e-12);
        assert!((x(2.0) - 0.0).abs() < 1e-12, "{}", x(2.0));
        assert!((x(4.0) - 1.0).abs() < 1e-12);
        assert!((x(9.0) - 1.0).abs() < 1e-12, "holds at the target");
        assert!((x(12.0) - 0.0).abs() < 1e-9, "back leg from the target");
        assert!((x(20.0) + 1.0).abs() < 1e-9, "back at the start");
        assert!(r.pose_at(3.0).rotation.angle_to(&start.rotation) < 1e-12);
        assert!((r.goal_at(1.0).translation.vector.x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn speed_zero_is_a_step_to_the_target() {
        let r = started(false, 0.0);
        assert!((r.pose_at(0.0).translation.vector.x - 1.0).abs() < 1e-12);
    }
}
