//! `RobotGeometry`: the robot's collision shapes (spheres and capsules per link, from the robot file),
//! the pairs of them checked against each other (self-collision) and the margin every pair keeps.
use super::geometry::{PlacedShape, RobotShape};
use super::rows::PairRef;
use crate::model::urdf::{JointKind, KinematicTree};
use crate::model::{world_from_base, KinematicsData};
use nalgebra::Point3;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct RobotGeometry {
    pub shapes: Vec<RobotShape>,
    /// pairs (i, j), i < j, of shape indices kept apart (see `self_pairs`)
    pub self_pairs: Vec<(usize, usize)>,
    /// the signed distance every robot-world pair keeps, m
    pub margin_m: f64,
    /// the signed distance every self pair keeps, m
    pub self_margin_m: f64,
    /// link pairs never checked against each other (robot file `collision.allowed_pairs`)
    pub allowed_pairs: Vec<[String; 2]>,
    /// per shape: whether its link may touch the objects a stage allows (a base or gripper link,
    /// `RobotModel::may_touch_allowed`); such pairs are left out against `Obstacles::touchable` solids
    pub may_touch_allowed: Vec<bool>,
}

impl RobotGeometry {
    /// The signed distance pair `pair` keeps: `margin_m` against the world, `self_margin_m` for itself.
    pub fn margin_for(&self, pair: PairRef) -> f64 {
        match pair {
            PairRef::World { .. } => self.margin_m,
            PairRef::Robot { .. } => self.self_margin_m,
        }
    }

    /// The larger of the two margins (activation distances are measured from it).
    pub fn max_margin(&self) -> f64 {
        self.margin_m.max(self.self_margin_m)
    }

    /// Shape `i` placed in the world at state `x`; `kin` holds the forward kinematics of x's arm joints.
    pub fn place(&self, i: usize, x: &[f64], kin: &KinematicsData) -> PlacedShape {
        let s = &self.shapes[i];
        let world_from_link = world_from_base(x[0], x[1], x[2]) * kin.base_from_link[s.link.0];
        let (a, b) = s.segment();
        PlacedShape {
            a: world_from_link * Point3::from(a),
            b: world_from_link * Point3::from(b),
            radius: s.radius,
        }
    }

    /// "link[k]": the k-th shape on its link (how messages name a shape).
    pub fn label(&self, i: usize) -> String {
        let link = &self.shapes[i].link_name;
        let k = self.shapes[..i]
            .iter()
            .filter(|s| &s.link_name == link)
            .count();
        format!("{link}[{k}]")
    }
}

/// The link carrying `link` rigidly: up the tree through fixed joints.
fn body(tree: &KinematicTree, mut link: usize) -> usize {
    while let Some(j) = tree.links[link].parent_joint {
        if tree.joints[j].kind != JointKind::Fixed {
            break;
        }
        link = tree.joints[j].parent_link;
    }
    link
}

/// The body a body hangs from (None for the root's).
fn parent_body(tree: &KinematicTree, body_link: usize) -> Option<usize> {
    tree.links[body_link]
        .parent_joint
        .map(|j| body(tree, tree.joints[j].parent_link))
}

/// The shape pairs self-collision checks: shapes on different rigid bodies (links joined by fixed
/// joints are one body) that are not joined by one joint, at least one of them moved by the arm
/// (`moved_by_arm[link]`), and not named in `allowed` (pairs of link names, either order).
pub fn self_pairs(
    tree: &KinematicTree,
    shapes: &[RobotShape],
    moved_by_arm: &[bool],
    allowed: &[[String; 2]],
) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for i in 0..shapes.len() {
        for j in i + 1..shapes.len() {
            let (la, lb) = (shapes[i].link.0, shapes[j].link.0);
            if !(moved_by_arm[la] || moved_by_arm[lb]) {
                continue;
            }
            let (ba, bb) = (body(tree, la), body(tree, lb));
            let adjacent =
                ba == bb || parent_body(tree, ba) == Some(bb) || parent_body(tree, bb) == Some(ba);
            let (na, nb) = (&shapes[i].link_name, &shapes[j].link_name);
            let is_allowed = allowed
                .iter()
                .any(|[x, y]| (x == na && y == nb) || (x == nb && y == na));
            if !adjacent && !is_allowed {
                pairs.push((i, j));
            }
        }
    }
    pairs
}
