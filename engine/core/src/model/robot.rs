//! `RobotModel`: the immutable whole-body model of a mobile manipulator, built from a robot TOML file and
//! the URDF it names. State x = (x, y, theta, q_1..n); control u = (wheel_left, wheel_right, qdot_1..n) for
//! a diff-drive base or (vx, vy, omega, qdot_1..n) (base frame) for an omni base.
use super::error::ModelError;
use super::robot_file::GripperSection;
use super::robot_file::RobotFile;
use super::urdf::{load_urdf, CollisionShape, JointKind, KinematicTree};
use crate::collision::RobotGeometry;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::path::{Path, PathBuf};

/// A wheel's URDF radius may differ from `wheel_radius_m` by this much (odometry 1 % off at R = 0.1 m).
const WHEEL_RADIUS_TOLERANCE_M: f64 = 1e-3;

/// Index of a link frame in the model, resolved from its name once.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FrameId(pub usize);

#[derive(Clone, Debug, PartialEq)]
pub enum BaseKind {
    /// v = R/2 (wr + wl), omega = R/L (wr - wl)
    DiffDrive { wheel_radius: f64, track_width: f64 },
    /// body-frame velocities (vx, vy, omega)
    Omni,
}

impl BaseKind {
    /// number of base controls: 2 wheel speeds, or 3 body velocities
    pub fn n_controls(&self) -> usize {
        match self {
            BaseKind::DiffDrive { .. } => 2,
            BaseKind::Omni => 3,
        }
    }
}

/// An arm joint as the engine uses it (URDF limits, SI units).
#[derive(Clone, Debug, PartialEq)]
pub struct JointInfo {
    pub name: String,
    /// rad (or m for prismatic)
    pub lower: f64,
    pub upper: f64,
    /// rad/s (or m/s)
    pub velocity: f64,
    pub effort: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Gripper {
    pub joints: Vec<String>,
    /// joint position when open / closed: m for prismatic fingers, rad for revolute ones
    pub open: f64,
    pub closed: f64,
    /// the link the fingers hang from (their joints' common parent): what a push on "the hand" pushes
    pub hand_link: String,
    /// the slowest finger joint's URDF velocity limit, m/s (or rad/s); infinite when the URDF gives none
    pub speed: f64,
}

impl Gripper {
    /// How long the fingers take from open to closed at their velocity limit, s.
    pub fn travel_time_s(&self) -> f64 {
        (self.open - self.closed).abs() / self.speed
    }
}

fn check_gripper(
    g: &GripperSection,
    file: &RobotFile,
    tree: &KinematicTree,
    urdf_path: &Path,
) -> Result<Gripper, String> {
    if g.joints.is_empty() {
        return Err(
            "[gripper] joints is empty (leave the [gripper] section out for a robot without one)"
                .into(),
        );
    }
    let mut kinds = Vec::new();
    let mut parents = Vec::new();
    let mut speed = f64::INFINITY;
    for (i, name) in g.joints.iter().enumerate() {
        if g.joints[..i].contains(name) {
            return Err(format!("[gripper] joints lists '{name}' twice"));
        }
        if file.arm_joints.contains(name) {
            return Err(format!(
                "[gripper] joints: '{name}' is an arm joint (in arm_joints)"
            ));
        }
        if file.base.wheel_joints.iter().flatten().any(|w| w == name) {
            return Err(format!(
                "[gripper] joints: '{name}' is a wheel joint ([base] wheel_joints)"
            ));
        }
        let j = tree.joint_index(name).ok_or_else(|| {
            format!(
                "[gripper] joints: '{name}' is not a joint of {}",
                urdf_path.display()
            )
        })?;
        let tj = &tree.joints[j];
        if !tj.kind.is_movable() {
            return Err(format!("[gripper] joints: '{name}' is fixed in the URDF"));
        }
        kinds.push(tj.kind);
        parents.push(tj.parent_link);
        if tj.velocity > 0.0 {
            speed = speed.min(tj.velocity);
        }
    }
    let prismatic = kinds[0] == JointKind::Prismatic;
    if kinds
        .iter()
        .any(|k| (*k == JointKind::Prismatic) != prismatic)
    {
        return Err("[gripper] joints mix prismatic and revolute joints".into());
    }
    let (unit, open, closed, other) = if prismatic {
        ("m", g.open_m, g.closed_m, g.open_rad.or(g.closed_rad))
    } else {
        ("rad", g.open_rad, g.closed_rad, g.open_m.or(g.closed_m))
    };
    let kind = if prismatic { "prismatic" } else { "revolute" };
    if other.is_some() {
        return Err(format!(
            "[gripper] the joints are {kind}: give open_{unit} and closed_{unit}, not open_{0}/closed_{0}",
            if prismatic { "rad" } else { "m" }
        ));
    }
    let (Some(open), Some(closed)) = (open, closed) else {
        return Err(format!(
            "[gripper] needs open_{unit} and closed_{unit} ({kind} joints)"
        ));
    };
    for (key, v) in [("open", open), ("closed", closed)] {
        for name in &g.joints {
            let tj = &tree.joints[tree.joint_index(name).expect("checked above")];
            if !v.is_finite() || v < tj.lower - 1e-9 || v > tj.upper + 1e-9 {
                return Err(format!(
                    "[gripper] {key}_{unit} = {v} is outside joint '{name}' limits [{}, {}]",
                    tj.lower, tj.upper
                ));
            }
        }
    }
    if let Some(f) = g.force_n {
        if !(f.is_finite() && f > 0.0) {
            return Err(format!("[gripper] force_n = {f} must be > 0"));
        }
    }
    // the hand: the parent of the first finger joint, walked up past other finger links (a linkage)
    let mut hand = parents[0];
    while let Some(j) = tree.links[hand].parent_joint {
        if !g.joints.contains(&tree.joints[j].name) {
            break;
        }
        hand = tree.joints[j].parent_link;
    }
    Ok(Gripper {
        joints: g.joints.clone(),
        open,
        closed,
        hand_link: tree.links[hand].name.clone(),
        speed,
    })
}

/// `[sim]`: gains one per arm joint, positive; casters are links fixed to the base.
fn check_sim(
    file: &RobotFile,
    tree: &KinematicTree,
    wheels: &[String],
    urdf_path: &Path,
) -> Result<(), String> {
    let n = file.arm_joints.len();
    for (key, v) in [("arm_kp", &file.sim.arm_kp), ("arm_kd", &file.sim.arm_kd)] {
        let Some(v) = v else { continue };
        if v.len() != n {
            return Err(format!(
                "[sim] {key} has {} values but there are {n} arm joints",
                v.len()
            ));
        }
        if let Some((i, g)) = v
            .iter()
            .enumerate()
            .find(|(_, g)| !(g.is_finite() && **g > 0.0))
        {
            return Err(format!(
                "[sim] {key}[{i}] = {g} (joint '{}') must be > 0",
                file.arm_joints[i]
            ));
        }
    }
    if file.sim.arm_kp.is_some() != file.sim.arm_kd.is_some() {
        return Err(
            "[sim] give arm_kp and arm_kd together (or neither: both derived from the URDF)".into(),
        );
    }
    for name in file.sim.caster_links.iter().flatten() {
        let l = tree.link_index(name).ok_or_else(|| {
            format!(
                "[sim] caster_links: '{name}' is not a link of {}",
                urdf_path.display()
            )
        })?;
        let mut at = l;
        while let Some(j) = tree.links[at].parent_joint {
            let tj = &tree.joints[j];
            if file.arm_joints.contains(&tj.name) || wheels.contains(&tj.name) {
                return Err(format!(
                    "[sim] caster_links: '{name}' moves with joint '{}': a caster hangs from the base, not from \
                     the arm or a driven wheel",
                    tj.name
                ));
            }
            at = tj.parent_link;
        }
        if l == 0 {
            return Err(format!(
                "[sim] caster_links: '{name}' is the base link itself"
            ));
        }
    }
    Ok(())
}

/// The whole-body model. Immutable after loading; per-call buffers live in `KinematicsData`.
#[derive(Clone, Debug)]
pub struct RobotModel {
    pub(crate) name: String,
    pub(crate) toml_path: PathBuf,
    pub(crate) urdf_path: PathBuf,
    pub(crate) tree: KinematicTree,
    pub(crate) base: BaseKind,
    pub(crate) base_control_max: Vec<f64>,
    pub(crate) wheel_joints: Vec<String>,
    pub(crate) arm: Vec<JointInfo>,
    /// for each tree joint, its arm index (None: not part of the state)
    pub(crate) joint_arm_index: Vec<Option<usize>>,
    /// for each link, the arm joints on its path from the base, as (arm index, tree link index of the joint's child)
    pub(crate) link_arm_ancestors: Vec<Vec<(usize, usize)>>,
    pub(crate) ee_link: FrameId,
    pub(crate) link_from_ee: Isometry3<f64>,
    pub(crate) position_margin: f64,
    pub(crate) velocity_scale: f64,
    pub(crate) ready_pose: Vec<f64>,
    pub(crate) collision: RobotGeometry,
    pub(crate) gripper: Option<Gripper>,
    /// what `wbmpc model --check` lists as missing or suspicious (the file loads regardless)
    pub(crate) findings: Vec<Finding>,
}

/// Something a robot file leaves to a default, or that will probably not do what its author meant.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    /// the robot file's field or the URDF element it concerns, e.g. `ready_pose`, `link 'link2' <inertia>`
    pub field: String,
    pub message: String,
}

impl RobotModel {
    /// Load a robot TOML file (and the URDF it names, relative to the TOML file) and validate both.
    pub fn load(toml_path: &Path) -> Result<RobotModel, ModelError> {
        let text = std::fs::read_to_string(toml_path)
            .map_err(|e| ModelError::new(toml_path, format!("cannot read robot file: {e}")))?;
        let file: RobotFile = toml::from_str(&text).map_err(|e| {
            ModelError::new(
                toml_path,
                format!("invalid robot file: {}", e.to_string().trim()),
            )
        })?;
        let urdf_path = toml_path
            .parent()
            .unwrap_or(Path::new("."))
            .join(&file.urdf);
        let tree = load_urdf(&urdf_path)?;
        Self::from_parts(file, tree, toml_path, &urdf_path)
    }

    /// Resolve `--robot NAME|PATH`: a path to a .toml file, or a name looked up as `<robots_dir>/<NAME>.toml`.
    pub fn resolve(name_or_path: &str, robots_dir: &Path) -> Result<RobotModel, ModelError> {
        let p = Path::new(name_or_path);
        if p.extension().is_some_and(|e| e == "toml") || p.components().count() > 1 {
            return Self::load(p);
        }
        let candidate = robots_dir.join(format!("{name_or_path}.toml"));
        if !candidate.exists() {
            let known: Vec<String> = std::fs::read_dir(robots_dir)
                .map(|d| {
                    d.filter_map(|e| e.ok())
                        .filter_map(|e| {
                            e.path()
                                .file_stem()
                                .filter(|_| e.path().extension().is_some_and(|x| x == "toml"))
                                .map(|s| s.to_string_lossy().into_owned())
                        })
                        .collect()
                })
                .unwrap_or_default();
            return Err(ModelError::new(
                &candidate,
                format!(
                    "no robot named '{name_or_path}' (known robots in {}: {})",
                    robots_dir.display(),
                    if known.is_empty() {
                        "none".into()
                    } else {
                        known.join(", ")
                    }
                ),
            ));
        }
        Self::load(&candidate)
    }

    fn from_parts(
        file: RobotFile,
        tree: KinematicTree,
        toml_path: &Path,
        urdf_path: &Path,
    ) -> Result<RobotModel, ModelError> {
        let err = |what: String| ModelError::new(toml_path, what);
        let link = |name: &str, role: &str| {
            tree.link_index(name).ok_or_else(|| {
                err(format!(
                    "{role} link '{name}' is not in {}",
                    urdf_path.display()
                ))
            })
        };
        let base_link = link(&file.base_link, "base")?;
        if base_link != 0 {
            return Err(err(format!(
                "base link '{}' must be the root of the URDF (the root is '{}')",
                file.base_link, tree.links[0].name
            )));
        }
        let base = match file.base.kind.as_str() {
            "diff-drive" => {
                let r = file.base.wheel_radius_m.ok_or_else(|| {
                    err("[base] kind = \"diff-drive\" needs wheel_radius_m".into())
                })?;
                let l = file.base.track_width_m.ok_or_else(|| {
                    err("[base] kind = \"diff-drive\" needs track_width_m".into())
                })?;
                if !(r.is_finite() && r > 0.0 && l.is_finite() && l > 0.0) {
                    return Err(err(format!(
                        "[base] wheel_radius_m ({r}) and track_width_m ({l}) must be > 0"
                    )));
                }
                BaseKind::DiffDrive {
                    wheel_radius: r,
                    track_width: l,
                }
            }
            "omni" => BaseKind::Omni,
            other => {
                return Err(err(format!(
                    "[base] kind = \"{other}\": expected \"diff-drive\" or \"omni\""
                )))
            }
        };
        let base_control_max = match base {
            BaseKind::DiffDrive { .. } => vec![file.base.wheel_speed_max_radps.unwrap_or(10.0); 2],
            BaseKind::Omni => {
                let v = file.base.speed_max_mps.unwrap_or(1.0);
                vec![v, v, file.base.turn_rate_max_radps.unwrap_or(1.0)]
            }
        };
        if base_control_max
            .iter()
            .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return Err(err("[base] speed limits must be finite and > 0".into()));
        }
        let wheel_joints = file.base.wheel_joints.clone().unwrap_or_default();
        match base {
            BaseKind::DiffDrive { wheel_radius, .. } => {
                if wheel_joints.len() != 2 {
                    return Err(err(format!(
                        "[base] wheel_joints must name 2 joints (left, right) for a diff-drive base, got {}",
                        wheel_joints.len()
                    )));
                }
                for (i, w) in wheel_joints.iter().enumerate() {
                    if wheel_joints[..i].contains(w) {
                        return Err(err(format!(
                            "[base] wheel_joints lists '{w}' twice: left and right must be different joints"
                        )));
                    }
                    if file.arm_joints.contains(w) {
                        return Err(err(format!(
                            "[base] wheel_joints: '{w}' is an arm joint (in arm_joints) and cannot be a wheel"
                        )));
                    }
                    let j = tree.joint_index(w).ok_or_else(|| {
                        err(format!(
                            "[base] wheel_joints: '{w}' is not a joint of {}",
                            urdf_path.display()
                        ))
                    })?;
                    let tj = &tree.joints[j];
                    if !tj.kind.is_movable() {
                        return Err(err(format!(
                            "[base] wheel_joints: '{w}' is fixed in the URDF"
                        )));
                    }
                    if tj.velocity <= 0.0 {
                        return Err(err(format!(
                            "[base] wheel_joints: '{w}' has velocity limit {} in {}: pybullet cannot turn the \
                             wheel; fix: set <limit velocity=\"...\"> (rad/s)",
                            tj.velocity,
                            urdf_path.display()
                        )));
                    }
                    if let CollisionShape::Round(r) = tree.links[tj.child_link].collision {
                        if (r - wheel_radius).abs() > WHEEL_RADIUS_TOLERANCE_M {
                            return Err(err(format!(
                                "[base] wheel_radius_m = {wheel_radius} but wheel '{w}' (link '{}') has radius {r} \
                                 in {}: the simulated base would move {:.1} % {} than the model says",
                                tree.links[tj.child_link].name,
                                urdf_path.display(),
                                100.0 * (r / wheel_radius - 1.0).abs(),
                                if r > wheel_radius { "faster" } else { "slower" }
                            )));
                        }
                    }
                }
            }
            BaseKind::Omni => {
                let b = &file.base;
                if b.wheel_joints.is_some()
                    || b.wheel_radius_m.is_some()
                    || b.track_width_m.is_some()
                    || b.wheel_speed_max_radps.is_some()
                {
                    return Err(err(
                        "[base] kind = \"omni\" takes no wheel_* or track_width_m keys (the base follows a body \
                         twist; bound it with speed_max_mps and turn_rate_max_radps)"
                            .into(),
                    ));
                }
            }
        }
        if matches!(base, BaseKind::DiffDrive { .. })
            && (file.base.speed_max_mps.is_some() || file.base.turn_rate_max_radps.is_some())
        {
            return Err(err(
                "[base] speed_max_mps and turn_rate_max_radps are for kind = \"omni\"; a diff-drive base is \
                 bounded by wheel_speed_max_radps"
                    .into(),
            ));
        }
        if file.arm_joints.is_empty() {
            return Err(err("arm_joints is empty".into()));
        }
        let mut joint_arm_index = vec![None; tree.joints.len()];
        let mut arm = Vec::new();
        for (i, name) in file.arm_joints.iter().enumerate() {
            let j = tree.joint_index(name).ok_or_else(|| {
                err(format!(
                    "arm joint '{name}' is not in {}",
                    urdf_path.display()
                ))
            })?;
            let tj = &tree.joints[j];
            if !tj.kind.is_movable() {
                return Err(err(format!("arm joint '{name}' is fixed in the URDF")));
            }
            if joint_arm_index[j].is_some() {
                return Err(err(format!("arm joint '{name}' is listed twice")));
            }
            if tj.velocity.is_nan() || tj.velocity <= 0.0 {
                return Err(err(format!(
                    "arm joint '{name}' has velocity limit {} in {}: the MPC could not move it; fix: set \
                     <limit velocity=\"...\"> (rad/s)",
                    tj.velocity,
                    urdf_path.display()
                )));
            }
            joint_arm_index[j] = Some(i);
            arm.push(JointInfo {
                name: name.clone(),
                lower: tj.lower,
                upper: tj.upper,
                velocity: tj.velocity,
                effort: tj.effort,
            });
        }
        let ee_link = link(&file.end_effector.link, "end-effector")?;
        {
            let mut l = ee_link;
            let mut below_arm = false;
            while let Some(j) = tree.links[l].parent_joint {
                below_arm |= file.arm_joints.contains(&tree.joints[j].name);
                l = tree.joints[j].parent_link;
            }
            if !below_arm {
                return Err(err(format!(
                    "[end_effector] link = \"{}\" is not below the arm: no arm joint lies between '{}' and it",
                    file.end_effector.link, file.base_link
                )));
            }
        }
        // the arm joints, in order, must be exactly the movable joints on the path base -> EE
        let mut path = Vec::new();
        let mut l = ee_link;
        while let Some(j) = tree.links[l].parent_joint {
            if tree.joints[j].kind.is_movable() {
                path.push(j);
            }
            l = tree.joints[j].parent_link;
        }
        path.reverse();
        let path_names: Vec<&str> = path.iter().map(|&j| tree.joints[j].name.as_str()).collect();
        if path_names
            != file
                .arm_joints
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>()
        {
            return Err(err(format!(
                "arm_joints [{}] are not the movable joints from '{}' to '{}', which are [{}] in that order",
                file.arm_joints.join(", "),
                file.base_link,
                file.end_effector.link,
                path_names.join(", ")
            )));
        }
        let mut link_arm_ancestors = vec![Vec::new(); tree.links.len()];
        for li in 1..tree.links.len() {
            let j = tree.links[li]
                .parent_joint
                .expect("non-root link has a parent");
            let mut chain = link_arm_ancestors[tree.joints[j].parent_link].clone();
            if let Some(a) = joint_arm_index[j] {
                chain.push((a, li));
            }
            link_arm_ancestors[li] = chain;
        }
        let (o, r) = (
            file.end_effector.offset_xyz_m,
            file.end_effector.offset_rpy_rad,
        );
        if !o.iter().chain(r.iter()).all(|v| v.is_finite()) {
            return Err(err("[end_effector] offset must be finite".into()));
        }
        let link_from_ee = Isometry3::from_parts(
            Translation3::new(o[0], o[1], o[2]),
            UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
        );
        let lim = &file.limits;
        if !(lim.position_margin_rad.is_finite() && lim.position_margin_rad >= 0.0) {
            return Err(err(format!(
                "[limits] position_margin_rad = {} must be >= 0",
                lim.position_margin_rad
            )));
        }
        if !(lim.velocity_scale > 0.0 && lim.velocity_scale <= 1.0) {
            return Err(err(format!(
                "[limits] velocity_scale = {} must be in (0, 1]",
                lim.velocity_scale
            )));
        }
        for a in &arm {
            if a.lower.is_finite() && a.upper - a.lower <= 2.0 * lim.position_margin_rad {
                return Err(err(format!(
                    "[limits] position_margin_rad leaves no range for joint '{}'",
                    a.name
                )));
            }
        }
        let ready_pose = match &file.ready_pose {
            Some(p) => {
                if p.len() != arm.len() {
                    return Err(err(format!(
                        "ready_pose has {} values but there are {} arm joints",
                        p.len(),
                        arm.len()
                    )));
                }
                let m = lim.position_margin_rad;
                for (i, (v, a)) in p.iter().zip(&arm).enumerate() {
                    if !v.is_finite() || *v < a.lower + m || *v > a.upper - m {
                        return Err(err(format!(
                            "ready_pose[{i}] = {v} for joint '{}' is outside its limits [{}, {}] less \
                             position_margin_rad {m}: the run would start against a bound",
                            a.name, a.lower, a.upper
                        )));
                    }
                }
                p.clone()
            }
            None => arm
                .iter()
                .map(|a| {
                    if a.lower.is_finite() {
                        0.5 * (a.lower + a.upper)
                    } else {
                        0.0
                    }
                })
                .collect(),
        };
        let collision =
            super::collision_shapes::from_file(&file, &tree, &link_arm_ancestors, urdf_path)
                .map_err(err)?;
        let gripper = match &file.gripper {
            Some(g) => Some(check_gripper(g, &file, &tree, urdf_path).map_err(err)?),
            None => None,
        };
        check_sim(&file, &tree, &wheel_joints, urdf_path).map_err(err)?;
        let findings = super::findings::findings(&file, &tree, &arm, urdf_path);
        let mut model = RobotModel {
            findings,
            name: file.name,
            toml_path: toml_path.to_path_buf(),
            urdf_path: urdf_path.to_path_buf(),
            tree,
            base,
            base_control_max,
            wheel_joints,
            arm,
            joint_arm_index,
            link_arm_ancestors,
            ee_link: FrameId(ee_link),
            link_from_ee,
            position_margin: lim.position_margin_rad,
            velocity_scale: lim.velocity_scale,
            ready_pose,
            collision,
            gripper,
        };
        model.collision.may_touch_allowed = (0..model.collision.shapes.len())
            .map(|i| model.may_touch_allowed(model.collision.shapes[i].link.0))
            .collect();
        super::collision_shapes::check_ready_pose(&model).map_err(err)?;
        Ok(model)
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn toml_path(&self) -> &Path {
        &self.toml_path
    }
    pub fn urdf_path(&self) -> &Path {
        &self.urdf_path
    }
    pub fn tree(&self) -> &KinematicTree {
        &self.tree
    }
    pub fn base(&self) -> &BaseKind {
        &self.base
    }
    /// bound on |u_i| for each base control (rad/s wheel speeds, or m/s and rad/s for omni)
    pub fn base_control_max(&self) -> &[f64] {
        &self.base_control_max
    }
    pub fn wheel_joints(&self) -> &[String] {
        &self.wheel_joints
    }
    pub fn base_link(&self) -> &str {
        &self.tree.links[0].name
    }
    pub fn ee_link(&self) -> &str {
        &self.tree.links[self.ee_link.0].name
    }
    pub fn ee_frame(&self) -> FrameId {
        self.ee_link
    }
    /// the fixed offset of the end effector in its link frame
    pub fn link_from_ee(&self) -> &Isometry3<f64> {
        &self.link_from_ee
    }
    pub fn arm_joints(&self) -> &[JointInfo] {
        &self.arm
    }
    pub fn n_arm(&self) -> usize {
        self.arm.len()
    }
    /// state dimension: 3 + n
    pub fn nx(&self) -> usize {
        3 + self.arm.len()
    }
    /// control dimension: base controls + n
    pub fn nu(&self) -> usize {
        self.base.n_controls() + self.arm.len()
    }
    pub fn position_margin(&self) -> f64 {
        self.position_margin
    }
    pub fn velocity_scale(&self) -> f64 {
        self.velocity_scale
    }
    pub fn ready_pose(&self) -> &[f64] {
        &self.ready_pose
    }
    /// The collision shapes, the self pairs and the margin (robot file `[[collision_spheres]]`,
    /// `[[collision_capsules]]`, `[collision]`).
    pub fn collision(&self) -> &RobotGeometry {
        &self.collision
    }
    pub fn gripper(&self) -> Option<&Gripper> {
        self.gripper.as_ref()
    }
    /// What the robot file leaves to defaults or gets probably wrong (`wbmpc model --check`).
    pub fn findings(&self) -> &[Finding] {
        &self.findings
    }
    /// Look a link frame up by name.
    pub fn frame_id(&self, name: &str) -> Option<FrameId> {
        self.tree.link_index(name).map(FrameId)
    }
    pub fn frame_name(&self, id: FrameId) -> &str {
        &self.tree.links[id.0].name
    }
    pub fn n_frames(&self) -> usize {
        self.tree.links.len()
    }
    /// Names of the state entries: x, y, theta, then the arm joints.
    pub fn state_names(&self) -> Vec<String> {
        ["x", "y", "theta"]
            .iter()
            .map(|s| s.to_string())
            .chain(self.arm.iter().map(|a| a.name.clone()))
            .collect()
    }
    /// Names of the control entries.
    pub fn control_names(&self) -> Vec<String> {
        let base: &[&str] = match self.base {
            BaseKind::DiffDrive { .. } => &["wheel_left", "wheel_right"],
            BaseKind::Omni => &["vx", "vy", "omega"],
        };
        base.iter()
            .map(|s| s.to_string())
            .chain(self.arm.iter().map(|a| format!("{}_vel", a.name)))
            .collect()
    }
    /// The default start state: base at the origin, arm in the ready pose.
    pub fn default_state(&self) -> nalgebra::DVector<f64> {
        let mut x = nalgebra::DVector::zeros(self.nx());
        x.rows_mut(3, self.n_arm())
            .copy_from_slice(&self.ready_pose);
        x
    }
}
