//! The reference scenario of the solver issue, shared with `../shared/peers/casadi_rti` so that wbmpc and
//! its peers are compared on exactly the same problem: panda-diffdrive, N = 20, dt = 0.1, start at the
//! origin in the ready pose, EE position target A for ticks 0-99 then B for ticks 100-199 (orientation =
//! the start orientation), Q = 10 I4, stage weight 1, terminal weight 10, manipulability weight 0.01,
//! R = diag(1e-3, 1e-3, 1e-2 x 7), two circular obstacles the base must keep 0.55 m from.
//! In 3-D: a sphere of radius 0.3 m on the base (at the height of the obstacles) against two low
//! cylinders (0.35 m tall), which is the peers' floor-plane constraint exactly, through the same
//! collision rows as every robot. The robot file's arm shapes and self pairs are left out: with them
//! phase B's arm, pressed against its joint limits, meets linearised self-collision rows it cannot
//! satisfy (primal-infeasible QPs, then a safe stop; see docs/collision.md).
use crate::collision::{Obstacles, RobotShape, RobotShapeKind, Solid, SolidKind};
use crate::model::RobotModel;
use crate::ocp::{
    HorizonParams, OcpSettings, OrientationError, TaskId, TaskKind, TaskReference, TaskSpec,
};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use std::sync::Arc;

pub const TARGET_A: [f64; 3] = [1.3, 0.2, 0.7];
pub const TARGET_B: [f64; 3] = [0.4, 1.3, 0.6];
/// obstacle centres; robot circle radius + obstacle radius = 0.55 m
pub const OBSTACLES: [[f64; 2]; 2] = [[0.7, -0.5], [1.0, 0.9]];
pub const COMBINED_RADIUS_M: f64 = 0.55;
const BASE_CIRCLE_RADIUS_M: f64 = 0.3;
/// height of the obstacles; the base sphere's centre is at half of it
const OBSTACLE_HEIGHT_M: f64 = 0.35;

/// The EE position errors at the ends of phase A and phase B [m] (NaN until the phase has ended):
/// the scenario's final errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseErrors {
    pub a: f64,
    pub b: f64,
}

impl Default for PhaseErrors {
    fn default() -> Self {
        PhaseErrors {
            a: f64::NAN,
            b: f64::NAN,
        }
    }
}

pub struct ReferenceScenario {
    pub model: Arc<RobotModel>,
    pub tasks: Vec<TaskSpec>,
    pub settings: OcpSettings,
    pub x0: DVector<f64>,
    pub world_from_start_ee: Isometry3<f64>,
    pub obstacles: Obstacles,
    pub ticks: usize,
    /// control period = dt (one RTI iteration per shooting interval, as in the peer)
    pub tick_s: f64,
    pub stage_weight: f64,
    pub terminal_weight: f64,
    pub manipulability_weight: f64,
}

impl ReferenceScenario {
    pub fn new(model: Arc<RobotModel>, n: usize) -> Self {
        let mut settings = OcpSettings::for_robot(&model);
        settings.n = n;
        settings.control_rate_cost = vec![0.0; model.nu()]; // the peers have no control-rate cost
        settings.lm_damping_max = settings.lm_damping; // the peers' regularisation is fixed
        let base = model.frame_id(model.base_link()).expect("base link");
        let shapes = vec![RobotShape {
            link: base,
            link_name: model.base_link().to_string(),
            kind: RobotShapeKind::Sphere {
                center: Vector3::new(0.0, 0.0, 0.5 * OBSTACLE_HEIGHT_M),
            },
            radius: BASE_CIRCLE_RADIUS_M,
        }];
        settings.collision = model.collision_geometry_with(shapes);
        settings.collision.margin_m = 0.0; // the peers' distance constraint exactly, whatever the robot file's
        let tasks = vec![TaskSpec {
            name: "ee_pose".into(),
            kind: TaskKind::EePose {
                orientation: OrientationError::Trace,
            },
            q_diag: vec![10.0; 4],
        }];
        let x0 = model.default_state();
        let world_from_start_ee = model.world_from_ee(x0.as_slice());
        let obstacles = Obstacles::new(
            OBSTACLES
                .iter()
                .map(|c| Solid {
                    kind: SolidKind::Cylinder {
                        radius: COMBINED_RADIUS_M - BASE_CIRCLE_RADIUS_M,
                        half_height: 0.5 * OBSTACLE_HEIGHT_M,
                    },
                    world_from_solid: Isometry3::from_parts(
                        Translation3::new(c[0], c[1], 0.5 * OBSTACLE_HEIGHT_M),
                        UnitQuaternion::identity(),
                    ),
                })
                .collect(),
        );
        ReferenceScenario {
            model,
            tasks,
            settings,
            x0,
            world_from_start_ee,
            obstacles,
            ticks: 200,
            tick_s: 0.1,
            stage_weight: 1.0,
            terminal_weight: 10.0,
            manipulability_weight: 0.01,
        }
    }

    /// The EE target of a tick: A for the first half of the run, B for the second.
    pub fn target(&self, tick: usize) -> Isometry3<f64> {
        let p = if tick < self.ticks / 2 {
            TARGET_A
        } else {
            TARGET_B
        };
        Isometry3::from_parts(
            Translation3::new(p[0], p[1], p[2]),
            self.world_from_start_ee.rotation,
        )
    }

    /// The EE position error [m] of the state `x` against the target of `tick`.
    pub fn ee_error(&self, x: &[f64], tick: usize) -> f64 {
        (self.model.world_from_ee(x).translation.vector - self.target(tick).translation.vector)
            .norm()
    }

    /// Keep the EE error of `x`, the state after `tick`, if that tick ends phase A or phase B.
    pub fn record_phase_end(&self, tick: usize, x: &[f64], errors: &mut PhaseErrors) {
        if tick + 1 == self.ticks / 2 {
            errors.a = self.ee_error(x, tick);
        }
        if tick + 1 == self.ticks {
            errors.b = self.ee_error(x, tick);
        }
    }

    /// Fill this tick's horizon parameters (the same target over the whole horizon, as in the peer).
    pub fn params_at(&self, tick: usize, params: &mut HorizonParams) {
        let n = params.n_knots() - 1;
        let target = self.target(tick);
        let row = params.weights.row_mut(TaskId(0));
        row[..n].fill(self.stage_weight);
        row[n] = self.terminal_weight;
        params.refs[0].fill(TaskReference::Pose(target));
        params
            .manipulability_weight
            .fill(self.manipulability_weight);
    }
}
