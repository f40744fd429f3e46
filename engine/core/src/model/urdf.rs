//! URDF loading (urdf-rs) and our own validation. urdf-rs and pybullet accept nonsense (lower > upper,
//! NaN limits, zero axes, negative mass, dangling links, loops); here each is refused with the joint or
//! link it concerns. The result is a `KinematicTree` with links ordered parents-first.
use super::error::ModelError;
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
}

impl JointKind {
    pub fn is_movable(self) -> bool {
        self != JointKind::Fixed
    }
}

#[derive(Clone, Debug)]
pub struct TreeJoint {
    pub name: String,
    pub kind: JointKind,
    pub parent_link: usize,
    pub child_link: usize,
    /// parent_link_from_joint at zero joint position
    pub origin: Isometry3<f64>,
    /// unit axis in the joint frame
    pub axis: Unit<Vector3<f64>>,
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub effort: f64,
}

#[derive(Clone, Debug)]
pub struct TreeLink {
    pub name: String,
    /// the joint whose child this link is (None for the root)
    pub parent_joint: Option<usize>,
    pub mass: f64,
    /// principal moments of inertia (eigenvalues of the URDF tensor), kg m^2
    pub principal_inertia: [f64; 3],
    /// the collision shape, as far as a wheel check needs it
    pub collision: CollisionShape,
}

/// A link's (first) collision geometry, reduced to what validation compares.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CollisionShape {
    None,
    /// radius of a cylinder, sphere or capsule, m
    Round(f64),
    /// a box or mesh: no radius to compare
    Other,
}

/// A validated kinematic tree. `links[0]` is the root; every link's parent comes before it.
#[derive(Clone, Debug)]
pub struct KinematicTree {
    pub name: String,
    pub links: Vec<TreeLink>,
    pub joints: Vec<TreeJoint>,
}

impl KinematicTree {
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Read and validate a URDF file.
pub fn load_urdf(path: &Path) -> Result<KinematicTree, ModelError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ModelError::new(path, format!("cannot read file: {e}")))?;
    parse_urdf(&text, path)
}

/// Validate URDF text; `path` is only used in messages.
pub fn parse_urdf(text: &str, path: &Path) -> Result<KinematicTree, ModelError> {
    let err = |what: String| ModelError::new(path, what);
    let robot =
        urdf_rs::read_from_string(text).map_err(|e| err(format!("not a valid URDF: {e}")))?;
    if robot.links.is_empty() {
        return Err(err("the URDF has no links".into()));
    }
    if let Some(link) = links_without_inertial(text) {
        return Err(err(inertial_message(&link)));
    }
    // links: unique names, sane mass and inertia
    let mut by_name: HashMap<&str, usize> = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if by_name.insert(l.name.as_str(), i).is_some() {
            return Err(err(format!("link '{}' is defined twice", l.name)));
        }
        let m = l.inertial.mass.value;
        if !m.is_finite() || m < 0.0 {
            return Err(err(format!(
                "link '{}' has mass {m}: mass must be finite and >= 0",
                l.name
            )));
        }
        let ine = &l.inertial.inertia;
        for (key, v) in [
            ("ixx", ine.ixx),
            ("iyy", ine.iyy),
            ("izz", ine.izz),
            ("ixy", ine.ixy),
            ("ixz", ine.ixz),
            ("iyz", ine.iyz),
        ] {
            if !v.is_finite() {
                return Err(err(format!("link '{}' has inertia {key} = {v}", l.name)));
            }
        }
        if ine.ixx < 0.0 || ine.iyy < 0.0 || ine.izz < 0.0 {
            return Err(err(format!(
                "link '{}' has a negative principal inertia",
                l.name
            )));
        }
        if !finite3(&l.inertial.origin.xyz.0) || !finite3(&l.inertial.origin.rpy.0) {
            return Err(err(format!(
                "link '{}' has a non-finite inertial origin",
                l.name
            )));
        }
    }
    // joints: known links, one parent per link, sane limits and axes
    let mut joint_names: HashMap<&str, usize> = HashMap::new();
    let mut parent_of: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut joints = Vec::with_capacity(robot.joints.len());
    for (ji, j) in robot.joints.iter().enumerate() {
        if joint_names.insert(j.name.as_str(), ji).is_some() {
            return Err(err(format!("joint '{}' is defined twice", j.name)));
        }
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => JointKind::Revolute,
            urdf_rs::JointType::Continuous => JointKind::Continuous,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            urdf_rs::JointType::Fixed => JointKind::Fixed,
            ref other => {
                return Err(err(format!(
                    "joint '{}' has type {other:?}, which wbmpc does not support",
                    j.name
                )))
            }
        };
        let parent = *by_name.get(j.parent.link.as_str()).ok_or_else(|| {
            err(format!(
                "joint '{}' names parent link '{}', which does not exist",
                j.name, j.parent.link
            ))
        })?;
        let child = *by_name.get(j.child.link.as_str()).ok_or_else(|| {
            err(format!(
                "joint '{}' names child link '{}', which does not exist",
                j.name, j.child.link
            ))
        })?;
        if parent == child {
            return Err(err(format!(
                "joint '{}' connects link '{}' to itself",
                j.name, j.parent.link
            )));
        }
        if let Some(other) = parent_of[child] {
            return Err(err(format!(
                "link '{}' has two parent joints ('{}' and '{}'): kinematic loops are not supported",
                j.child.link, robot.joints[other].name, j.name
            )));
        }
        parent_of[child] = Some(ji);
        let (xyz, rpy) = (j.origin.xyz.0, j.origin.rpy.0);
        if !finite3(&xyz) || !finite3(&rpy) {
            return Err(err(format!("joint '{}' has a non-finite origin", j.name)));
        }
        let origin = Isometry3::from_parts(
            Translation3::new(xyz[0], xyz[1], xyz[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        );
        let a = Vector3::from(j.axis.xyz.0);
        let axis = if kind.is_movable() {
            if !a.iter().all(|x| x.is_finite()) || a.norm() < 1e-9 {
                return Err(err(format!(
                    "joint '{}' has axis [{} {} {}]: the axis must be finite and non-zero",
                    j.name, a[0], a[1], a[2]
                )));
            }
            Unit::new_normalize(a)
        } else {
            Vector3::z_axis()
        };
        let lim = &j.limit;
        let (mut lower, mut upper) = (lim.lower, lim.upper);
        if kind.is_movable() {
            for (key, v) in [
                ("lower", lim.lower),
                ("upper", lim.upper),
                ("velocity", lim.velocity),
                ("effort", lim.effort),
            ] {
                if v.is_nan() {
                    return Err(err(format!("joint '{}' has {key} limit NaN", j.name)));
                }
            }
            if lim.velocity < 0.0 || lim.effort < 0.0 {
                return Err(err(format!(
                    "joint '{}' has a negative velocity or effort limit",
                    j.name
                )));
            }
        }
        match kind {
            JointKind::Revolute | JointKind::Prismatic => {
                if !lower.is_finite() || !upper.is_finite() {
                    return Err(err(format!(
                        "joint '{}' has an infinite position limit",
                        j.name
                    )));
                }
                if lower > upper {
                    return Err(err(format!(
                        "joint '{}' has lower limit {lower} > upper limit {upper}",
                        j.name
                    )));
                }
            }
            JointKind::Continuous => {
                lower = f64::NEG_INFINITY;
                upper = f64::INFINITY;
            }
            JointKind::Fixed => {}
        }
        joints.push(TreeJoint {
            name: j.name.clone(),
            kind,
            parent_link: parent,
            child_link: child,
            origin,
            axis,
            lower,
            upper,
            velocity: lim.velocity,
            effort: lim.effort,
        });
    }
    // exactly one root; every link reachable from it (else there is a loop)
    let roots: Vec<usize> = (0..robot.links.len())
        .filter(|&i| parent_of[i].is_none())
        .collect();
    if roots.len() != 1 {
        let names: Vec<&str> = roots
            .iter()
            .map(|&i| robot.links[i].name.as_str())
            .collect();
        return Err(err(if roots.is_empty() {
            "no root link: the joints form a loop".into()
        } else {
            format!(
                "more than one root link ({}): every link but one needs a parent joint",
                names.join(", ")
            )
        }));
    }
    // order parents-first (breadth first from the root)
    let mut order = vec![roots[0]];
    let mut head = 0;
    while head < order.len() {
        let l = order[head];
        head += 1;
        for j in &joints {
            if j.parent_link == l {
                order.push(j.child_link);
            }
        }
    }
    if order.len() != robot.links.len() {
        let missing: Vec<&str> = (0..robot.links.len())
            .filter(|i| !order.contains(i))
            .map(|i| robot.links[i].name.as_str())
            .collect();
        return Err(err(format!(
            "links {} are not connected to the root: the joints form a loop",
            missing.join(", ")
        )));
    }
    let mut new_index = vec![0; robot.links.len()];
    for (new, &old) in order.iter().enumerate() {
        new_index[old] = new;
    }
    for j in &mut joints {
        j.parent_link = new_index[j.parent_link];
        j.child_link = new_index[j.child_link];
    }
    let links = order
        .iter()
        .map(|&old| TreeLink {
            name: robot.links[old].name.clone(),
            parent_joint: parent_of[old],
            mass: robot.links[old].inertial.mass.value,
            principal_inertia: {
                let i = &robot.links[old].inertial.inertia;
                let m = nalgebra::Matrix3::new(
                    i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
                );
                let e = m.symmetric_eigenvalues();
                [e[0], e[1], e[2]]
            },
            collision: match robot.links[old].collision.first().map(|c| &c.geometry) {
                None => CollisionShape::None,
                Some(urdf_rs::Geometry::Cylinder { radius, .. })
                | Some(urdf_rs::Geometry::Capsule { radius, .. })
                | Some(urdf_rs::Geometry::Sphere { radius }) => CollisionShape::Round(*radius),
                Some(_) => CollisionShape::Other,
            },
        })
        .collect();
    Ok(KinematicTree {
        name: robot.name,
        links,
        joints,
    })
}

/// The message for a link without `<inertial>`; sim/wbmpc_sim/config.py says the same.
pub fn inertial_message(link: &str) -> String {
    format!(
        "link '{link}' has no <inertial> (pybullet would give it 1 kg, the engine 0 kg); fix: add one, with \
         <mass value=\"0\"/> for a frame without mass"
    )
}

/// The first link (a direct child of `<robot>`) without an `<inertial>` element. urdf-rs fills a missing one with
/// zeros, pybullet with 1 kg, so the raw XML is the only place the difference shows.
fn links_without_inertial(text: &str) -> Option<String> {
    use quick_xml::events::Event;
    let mut reader = quick_xml::Reader::from_str(text);
    let mut depth = 0usize;
    let mut current: Option<(String, bool)> = None;
    loop {
        let (start, empty) = match reader.read_event() {
            Ok(Event::Start(e)) => (Some(e), false),
            Ok(Event::Empty(e)) => (Some(e), true),
            Ok(Event::End(_)) => {
                depth = depth.saturating_sub(1);
                if depth == 1 {
                    if let Some((name, false)) = current.take() {
                        return Some(name);
                    }
                }
                continue;
            }
            // malformed XML was already refused by urdf-rs
            Ok(Event::Eof) | Err(_) => return None,
            Ok(_) => continue,
        };
        let Some(e) = start else { continue };
        let tag = e.name().as_ref().to_vec();
        if depth == 1 && tag == b"link" {
            let name = e
                .try_get_attribute("name")
                .ok()
                .flatten()
                .and_then(|a| a.unescape_value().ok().map(|v| v.into_owned()))
                .unwrap_or_default();
            if empty {
                return Some(name);
            }
            current = Some((name, false));
        } else if depth == 2 && tag == b"inertial" {
            if let Some(c) = current.as_mut() {
                c.1 = true;
            }
        }
        if !empty {
            depth += 1;
        }
    }
}
