//! What a behaviour script may know about the outside: the robot (`RobotInfo`), the world's named
//! frames (`FrameSource`), where imports are searched and the budget a script runs under.
use nalgebra::{DVector, Isometry3, Vector3};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// Named frames of the world (e.g. `door/handle`, `door/hinge`) at given world joint values.
/// Implemented by the world model; `StaticFrames` is a fixed table for tests and robot-only runs.
pub trait FrameSource: Send + Sync {
    /// `world_from_frame` at the given world joint values (missing joints take their initial values).
    fn frame(&self, name: &str, world_joints: &[(String, f64)]) -> Option<Isometry3<f64>>;
    /// Every frame name, for "did you mean" messages and `wbmpc doc`.
    fn frame_names(&self) -> Vec<String>;
    /// Names of the world's joints (e.g. `door/hinge`), for conditions on them.
    fn joint_names(&self) -> Vec<String>;
    /// Names of the world's obstacles (for `allow_contact`); empty = not checked.
    fn obstacle_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// The world joints at the start of a run (keypoints are computed from frames at these values).
    fn initial_joints(&self) -> Vec<(String, f64)> {
        self.joint_names().into_iter().map(|n| (n, 0.0)).collect()
    }
    /// The world's door geometry (leaf, handle, closer), for behaviours that size themselves to the door;
    /// None when the world has no door.
    fn door(&self) -> Option<wbmpc_core::world::Door> {
        None
    }
}

/// A fixed table of frames and joint names.
#[derive(Clone, Debug, Default)]
pub struct StaticFrames {
    pub frames: BTreeMap<String, Isometry3<f64>>,
    pub joints: Vec<String>,
    pub obstacles: Vec<String>,
    /// what `door_geometry()` reports (None: the table has no door)
    pub door: Option<wbmpc_core::world::Door>,
}

impl StaticFrames {
    pub fn new() -> Self {
        StaticFrames::default()
    }
    pub fn with_frame(mut self, name: &str, world_from_frame: Isometry3<f64>) -> Self {
        self.frames.insert(name.to_string(), world_from_frame);
        self
    }
    pub fn with_joint(mut self, name: &str) -> Self {
        self.joints.push(name.to_string());
        self
    }
    pub fn with_obstacle(mut self, name: &str) -> Self {
        self.obstacles.push(name.to_string());
        self
    }
    pub fn with_door(mut self, door: wbmpc_core::world::Door) -> Self {
        self.door = Some(door);
        self
    }
}

impl FrameSource for StaticFrames {
    fn frame(&self, name: &str, _world_joints: &[(String, f64)]) -> Option<Isometry3<f64>> {
        self.frames.get(name).copied()
    }
    fn frame_names(&self) -> Vec<String> {
        self.frames.keys().cloned().collect()
    }
    fn joint_names(&self) -> Vec<String> {
        self.joints.clone()
    }
    fn obstacle_names(&self) -> Vec<String> {
        self.obstacles.clone()
    }
    fn door(&self) -> Option<wbmpc_core::world::Door> {
        self.door.clone()
    }
}

/// What scripts and plans need from the robot model, as plain data (built once from the model).
#[derive(Clone, Debug, PartialEq)]
pub struct RobotInfo {
    pub name: String,
    pub arm_joints: Vec<String>,
    /// the named posture "ready", rad
    pub ready_pose: DVector<f64>,
    /// arm joint position limits, rad (length = arm_joints)
    pub joint_lower: Vec<f64>,
    pub joint_upper: Vec<f64>,
    /// number of base controls (2 for diff-drive wheel speeds, 3 for omni)
    pub n_base_u: usize,
    /// the shoulder (centre of the reach sphere) in the base frame, m
    pub base_from_shoulder: Vector3<f64>,
    /// radius of the reach sphere about the shoulder, m
    pub reach_m: f64,
    /// robot link frames in the world at the start state (`frame("<link name>")`), by name
    pub start_frames: BTreeMap<String, Isometry3<f64>>,
    /// the whole-body start state (x, y, theta, q...) used by `wbmpc check`'s dry run
    pub start_x: DVector<f64>,
    /// the EE pose at `start_x` (`ee()` in scripts)
    pub world_from_ee_start: Isometry3<f64>,
    /// the base link's pose at `start_x` (`base()` in scripts)
    pub world_from_base_start: Isometry3<f64>,
    /// the robot file's base link and EE link names
    pub base_link: String,
    pub ee_link: String,
    /// the gripper's joints (empty: the robot has no gripper, so gripper events are refused)
    pub gripper_joints: Vec<String>,
    /// "diff-drive" or "omni" (the robot file's `[base] kind`)
    pub base_kind: String,
}

impl RobotInfo {
    pub fn n_arm(&self) -> usize {
        self.arm_joints.len()
    }
}

/// Budgets of one script run (compile-time evaluation of the behaviour and its imports).
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptLimits {
    /// Rhai operations per run (an infinite loop stops here)
    pub max_operations: u64,
    /// wall clock per run
    pub max_wall_clock: Duration,
    /// nesting of function calls
    pub max_call_levels: usize,
    /// characters in one string
    pub max_string_size: usize,
    /// elements in one array
    pub max_array_size: usize,
    /// entries in one object map
    pub max_map_size: usize,
    /// modules one script may import
    pub max_modules: usize,
}

impl Default for ScriptLimits {
    fn default() -> Self {
        ScriptLimits {
            max_operations: 2_000_000,
            max_wall_clock: Duration::from_secs(2),
            max_call_levels: 48,
            max_string_size: 16 * 1024,
            max_array_size: 10_000,
            max_map_size: 1_000,
            max_modules: 64,
        }
    }
}

/// Everything a compile needs: the robot, the world's frames, the import search path and the budget.
#[derive(Clone)]
pub struct ScriptContext {
    pub robot: Arc<RobotInfo>,
    pub world: Arc<dyn FrameSource>,
    /// folders searched by `import "name"`, in order, after the behaviour's own folder
    pub search_path: Vec<PathBuf>,
    pub limits: ScriptLimits,
    /// top-level constants of the behaviour file replaced by these values (name -> value text;
    /// `wbmpc run --set NAME=VALUE`, `constants.rs`); kept for every recompile of a hot reload
    pub constants: BTreeMap<String, String>,
}

impl ScriptContext {
    pub fn new(robot: RobotInfo, world: Arc<dyn FrameSource>, search_path: Vec<PathBuf>) -> Self {
        ScriptContext {
            robot: Arc::new(robot),
            world,
            search_path,
            limits: ScriptLimits::default(),
            constants: BTreeMap::new(),
        }
    }

    /// The same context with these constant overrides (name -> value text).
    pub fn with_constants(mut self, constants: BTreeMap<String, String>) -> Self {
        self.constants = constants;
        self
    }

    /// The default search path: `WBMPC_BEHAVIOUR_PATH` (':'-separated), then the project `stdlib/`
    /// given by the caller (the behaviour's own folder always comes first, added per compile).
    pub fn default_search_path(stdlib: Option<PathBuf>) -> Vec<PathBuf> {
        let mut path: Vec<PathBuf> = std::env::var_os("WBMPC_BEHAVIOUR_PATH")
            .map(|v| {
                std::env::split_paths(&v)
                    .filter(|p| !p.as_os_str().is_empty())
                    .collect()
            })
            .unwrap_or_default();
        path.extend(stdlib);
        path
    }
}

impl std::fmt::Debug for ScriptContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScriptContext")
            .field("robot", &self.robot.name)
            .field("search_path", &self.search_path)
            .field("limits", &self.limits)
            .field("constants", &self.constants)
            .finish()
    }
}

impl RobotInfo {
    /// The facts scripts need, from the robot model: names, limits, the ready pose, link frames at
    /// the default start state, and the reach sphere (centred on the second arm joint, radius the
    /// summed link offsets from there to the EE: an upper bound, so no reachable target is refused).
    pub fn from_model(model: &wbmpc_core::model::RobotModel) -> RobotInfo {
        use wbmpc_core::model::FrameId;
        let x0 = model.default_state();
        let xs = x0.as_slice();
        let tree = model.tree();
        let arm = model.arm_joints();
        let start_frames: BTreeMap<String, Isometry3<f64>> = (0..model.n_frames())
            .map(|i| {
                (
                    model.frame_name(FrameId(i)).to_string(),
                    model.world_from_frame(xs, FrameId(i)),
                )
            })
            .collect();
        let shoulder_link = arm
            .get(1)
            .or(arm.first())
            .and_then(|j| tree.joint_index(&j.name))
            .map(|ji| tree.joints[ji].child_link);
        let (base_from_shoulder, reach_m) = match shoulder_link {
            Some(sl) => {
                let shoulder = model.world_from_frame(xs, FrameId(sl)).translation.vector;
                // walk up from the EE link to the shoulder link, summing joint offsets
                let ee = model.ee_frame().0;
                let mut reach = model.link_from_ee().translation.vector.norm();
                let mut link = ee;
                let mut guard = 0;
                while link != sl && guard < tree.links.len() {
                    let Some(j) = tree.links[link].parent_joint else {
                        break;
                    };
                    reach += tree.joints[j].origin.translation.vector.norm();
                    link = tree.joints[j].parent_link;
                    guard += 1;
                }
                if link == sl {
                    (shoulder, reach)
                } else {
                    (shoulder, 0.0)
                }
            }
            None => (Vector3::zeros(), 0.0),
        };
        RobotInfo {
            name: model.name().to_string(),
            arm_joints: arm.iter().map(|j| j.name.clone()).collect(),
            ready_pose: DVector::from_column_slice(model.ready_pose()),
            joint_lower: arm.iter().map(|j| j.lower).collect(),
            joint_upper: arm.iter().map(|j| j.upper).collect(),
            n_base_u: model.base().n_controls(),
            base_from_shoulder,
            reach_m,
            start_frames,
            world_from_ee_start: model.world_from_ee(xs),
            world_from_base_start: wbmpc_core::model::world_from_base(xs[0], xs[1], xs[2]),
            base_link: model.base_link().to_string(),
            ee_link: model.ee_link().to_string(),
            gripper_joints: model
                .gripper()
                .map(|g| g.joints.clone())
                .unwrap_or_default(),
            base_kind: match model.base() {
                wbmpc_core::model::BaseKind::DiffDrive { .. } => "diff-drive".into(),
                wbmpc_core::model::BaseKind::Omni => "omni".into(),
            },
            start_x: x0,
        }
    }
}

/// The world model's frames (`door/hinge`, `door/handle`, ...) as functions of its joints, with its
/// obstacles (for `allow_contact`). At compile time the joints are at the world's start (`initial_joints`).
impl FrameSource for wbmpc_core::world::World {
    fn frame(&self, name: &str, world_joints: &[(String, f64)]) -> Option<Isometry3<f64>> {
        wbmpc_core::world::World::frame(
            self,
            name,
            &wbmpc_core::world::WorldJoints::from_pairs(world_joints),
        )
    }
    fn frame_names(&self) -> Vec<String> {
        wbmpc_core::world::World::frame_names(self)
    }
    /// The door at the world file's `initial_angle_rad`: `frame(...)` in a script sees the world's start.
    fn initial_joints(&self) -> Vec<(String, f64)> {
        wbmpc_core::world::World::initial_joints(self)
            .as_slice()
            .to_vec()
    }
    fn joint_names(&self) -> Vec<String> {
        wbmpc_core::world::World::joint_names(self)
            .iter()
            .map(|s| s.to_string())
            .collect()
    }
    fn obstacle_names(&self) -> Vec<String> {
        self.shape_names()
    }
    fn door(&self) -> Option<wbmpc_core::world::Door> {
        self.door.clone()
    }
}
