//! The robot TOML file: what the URDF cannot say (base kind, arm joints, end effector, margins,
//! collision shapes). Unknown keys are errors.
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotFile {
    pub name: String,
    /// path of the URDF, relative to the TOML file
    pub urdf: String,
    pub base_link: String,
    pub arm_joints: Vec<String>,
    #[serde(default)]
    pub ready_pose: Option<Vec<f64>>,
    pub base: BaseSection,
    pub end_effector: EndEffectorSection,
    #[serde(default)]
    pub gripper: Option<GripperSection>,
    #[serde(default)]
    pub limits: LimitsSection,
    /// the floor circles of robot files before 3-D collision: refused with what to write instead
    #[serde(default)]
    pub collision_circles: Option<toml::Value>,
    #[serde(default)]
    pub collision_spheres: Vec<CollisionSphereSection>,
    #[serde(default)]
    pub collision_capsules: Vec<CollisionCapsuleSection>,
    #[serde(default)]
    pub collision: CollisionSection,
    /// what only the pybullet simulator uses (every key optional, defaults derived from the URDF)
    #[serde(default)]
    pub sim: SimSection,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseSection {
    /// "diff-drive" or "omni"
    pub kind: String,
    pub wheel_radius_m: Option<f64>,
    pub track_width_m: Option<f64>,
    pub wheel_joints: Option<Vec<String>>,
    /// diff-drive: wheel speed bound (rad/s); omni: bound on |vx|, |vy| (m/s) and |omega| (rad/s)
    pub wheel_speed_max_radps: Option<f64>,
    pub speed_max_mps: Option<f64>,
    pub turn_rate_max_radps: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndEffectorSection {
    pub link: String,
    #[serde(default)]
    pub offset_xyz_m: [f64; 3],
    #[serde(default)]
    pub offset_rpy_rad: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperSection {
    pub joints: Vec<String>,
    /// prismatic fingers: joint positions in m
    pub open_m: Option<f64>,
    pub closed_m: Option<f64>,
    /// revolute fingers: joint positions in rad
    pub open_rad: Option<f64>,
    pub closed_rad: Option<f64>,
    /// the simulator's finger force (N or N m); default: the URDF effort limit
    pub force_n: Option<f64>,
}

/// `[sim]`: the simulator's low-level control, defaults derived from the URDF (docs/robots.md).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSection {
    /// arm joint PD gains at 1 kHz, one per arm joint (N m/rad, N m s/rad); default: from the link inertias
    pub arm_kp: Option<Vec<f64>>,
    pub arm_kd: Option<Vec<f64>>,
    /// frictionless support links; default: links fixed to the base whose collision shape touches the floor
    pub caster_links: Option<Vec<String>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSection {
    #[serde(default)]
    pub position_margin_rad: f64,
    #[serde(default = "one")]
    pub velocity_scale: f64,
}

impl Default for LimitsSection {
    fn default() -> Self {
        LimitsSection {
            position_margin_rad: 0.0,
            velocity_scale: 1.0,
        }
    }
}

fn one() -> f64 {
    1.0
}

/// `[[collision_spheres]]`: a ball fixed to a link.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionSphereSection {
    pub link: String,
    /// centre in the link frame, m
    #[serde(default)]
    pub center_m: [f64; 3],
    pub radius_m: f64,
}

/// `[[collision_capsules]]`: the points within `radius_m` of the segment a-b, fixed to a link.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionCapsuleSection {
    pub link: String,
    /// segment end points in the link frame, m
    pub a_m: [f64; 3],
    pub b_m: [f64; 3],
    pub radius_m: f64,
}

/// `[collision]`: what the shapes keep from obstacles and from each other.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollisionSection {
    /// the signed distance every shape keeps from obstacles (and, unless `self_margin_m` says otherwise, from
    /// the robot's other shapes), m; default 0
    #[serde(default)]
    pub margin_m: f64,
    /// the signed distance the self pairs keep, m; default `margin_m`
    #[serde(default)]
    pub self_margin_m: Option<f64>,
    /// link pairs never checked against each other (beyond the links joined by one joint, never checked)
    #[serde(default)]
    pub allowed_pairs: Vec<[String; 2]>,
}
