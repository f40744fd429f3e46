//! The robot file's collision shapes (`[[collision_spheres]]`, `[[collision_capsules]]`, `[collision]`):
//! validated into a `RobotGeometry` with its self pairs, the old floor circles refused with what to
//! write instead, and no two checked shapes overlapping at the ready pose.
use super::robot::{FrameId, RobotModel};
use super::robot_file::RobotFile;
use super::urdf::KinematicTree;
use super::KinematicsData;
use crate::collision::{
    self_pairs, CollisionRows, Obstacles, PairRef, RobotGeometry, RobotShape, RobotShapeKind,
};
use nalgebra::Vector3;
use std::path::Path;

/// What a robot file with `[[collision_circles]]` is told.
pub const CIRCLES_MIGRATION: &str = "[[collision_circles]] (floor circles) were replaced by 3-D shapes: write \
[[collision_spheres]] with link, center_m and radius_m (a circle's offset_m becomes center_m, with z at the \
height of the part it covers) or [[collision_capsules]] with link, a_m, b_m and radius_m; \
`wbmpc model --robot FILE --collision` proposes them from the URDF's collision geometry (docs/robots.md)";

pub(super) fn from_file(
    file: &RobotFile,
    tree: &KinematicTree,
    link_arm_ancestors: &[Vec<(usize, usize)>],
    urdf_path: &Path,
) -> Result<RobotGeometry, String> {
    if file.collision_circles.is_some() {
        return Err(CIRCLES_MIGRATION.to_string());
    }
    let link = |name: &str, what: &str| {
        tree.link_index(name)
            .map(FrameId)
            .ok_or_else(|| format!("{what}: link '{name}' is not in {}", urdf_path.display()))
    };
    let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
    let mut shapes = Vec::new();
    for (i, s) in file.collision_spheres.iter().enumerate() {
        let what = format!("collision sphere #{} on '{}'", i + 1, s.link);
        if !(finite(&s.center_m) && s.radius_m.is_finite() && s.radius_m > 0.0) {
            return Err(format!("{what} needs a finite center_m and radius_m > 0"));
        }
        shapes.push(RobotShape {
            link: link(&s.link, &what)?,
            link_name: s.link.clone(),
            kind: RobotShapeKind::Sphere {
                center: Vector3::from(s.center_m),
            },
            radius: s.radius_m,
        });
    }
    for (i, c) in file.collision_capsules.iter().enumerate() {
        let what = format!("collision capsule #{} on '{}'", i + 1, c.link);
        if !(finite(&c.a_m) && finite(&c.b_m) && c.radius_m.is_finite() && c.radius_m > 0.0) {
            return Err(format!("{what} needs finite a_m, b_m and radius_m > 0"));
        }
        shapes.push(RobotShape {
            link: link(&c.link, &what)?,
            link_name: c.link.clone(),
            kind: RobotShapeKind::Capsule {
                a: Vector3::from(c.a_m),
                b: Vector3::from(c.b_m),
            },
            radius: c.radius_m,
        });
    }
    let margin = file.collision.margin_m;
    let self_margin = file.collision.self_margin_m.unwrap_or(margin);
    for (name, v) in [("margin_m", margin), ("self_margin_m", self_margin)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("collision.{name} = {v} must be finite and >= 0"));
        }
    }
    for (i, [a, b]) in file.collision.allowed_pairs.iter().enumerate() {
        let what = format!("collision.allowed_pairs #{}", i + 1);
        link(a, &what)?;
        link(b, &what)?;
    }
    let moved_by_arm: Vec<bool> = link_arm_ancestors.iter().map(|a| !a.is_empty()).collect();
    let self_pairs = self_pairs(tree, &shapes, &moved_by_arm, &file.collision.allowed_pairs);
    Ok(RobotGeometry {
        shapes,
        self_pairs,
        margin_m: margin,
        self_margin_m: self_margin,
        allowed_pairs: file.collision.allowed_pairs.clone(),
        // needs the gripper: filled by `RobotModel::load` once the model stands
        may_touch_allowed: Vec::new(),
    })
}

impl RobotModel {
    /// Does self-collision keep links `a` and `b` apart (by name)? True when a shape of one and a shape of
    /// the other form a checked self pair of the robot file's geometry; so false for links without shapes,
    /// links joined by one joint or fixed together, links no arm joint moves, `collision.allowed_pairs`
    /// and unknown names.
    pub fn checks_self_pair(&self, a: &str, b: &str) -> bool {
        let g = self.collision();
        g.self_pairs.iter().any(|&(i, j)| {
            let (x, y) = (&g.shapes[i].link_name, &g.shapes[j].link_name);
            (x == a && y == b) || (x == b && y == a)
        })
    }

    /// This robot's collision geometry with other shapes (a benchmark's own): the self pairs are found
    /// again, with the robot file's margin and allowed pairs.
    pub fn collision_geometry_with(&self, shapes: Vec<RobotShape>) -> RobotGeometry {
        let moved_by_arm: Vec<bool> = self
            .link_arm_ancestors
            .iter()
            .map(|a| !a.is_empty())
            .collect();
        let g = self.collision();
        RobotGeometry {
            self_pairs: self_pairs(&self.tree, &shapes, &moved_by_arm, &g.allowed_pairs),
            may_touch_allowed: shapes
                .iter()
                .map(|s| self.may_touch_allowed(s.link.0))
                .collect(),
            shapes,
            margin_m: g.margin_m,
            self_margin_m: g.self_margin_m,
            allowed_pairs: g.allowed_pairs.clone(),
        }
    }
}

/// Refuse shapes that are already closer than the margin at the ready pose: the self-collision
/// constraints could not hold from the start.
pub(super) fn check_ready_pose(model: &RobotModel) -> Result<(), String> {
    let g = model.collision();
    if g.self_pairs.is_empty() {
        return Ok(());
    }
    let x = model.default_state();
    let mut kin = KinematicsData::new(model);
    model.forward_kinematics(&x.as_slice()[3..], &mut kin);
    let mut rows = CollisionRows::new(model.nx(), 0);
    let (d, pair) = rows.clearance(g, x.as_slice(), &kin, &Obstacles::default());
    if let (true, Some(PairRef::Robot { a, b })) = (d < g.self_margin_m, pair) {
        return Err(format!(
            "collision shapes {} and {} are {:.3} m apart at the ready pose (self margin {} m): shrink or \
             move them, or add [\"{}\", \"{}\"] to collision.allowed_pairs",
            g.label(a),
            g.label(b),
            d,
            g.self_margin_m,
            g.shapes[a].link_name,
            g.shapes[b].link_name
        ));
    }
    Ok(())
}

/// A checked self pair of links and the smallest distance between their shapes over sampled arm
/// postures (`RobotModel::sample_self_distances`).
#[derive(Clone, Debug, PartialEq)]
pub struct SampledLinkPair {
    pub a: String,
    pub b: String,
    /// m; negative: the shapes overlapped in some posture
    pub min_distance_m: f64,
}

impl RobotModel {
    /// The "never in collision" test of MoveIt's Setup Assistant on this robot's own shapes: `samples`
    /// arm postures drawn uniformly within the joint limits (seeded, the same list for the same seed),
    /// and for every link pair that self-collision checks the smallest distance its shapes came to,
    /// closest first. A pair that never comes within the margin is a candidate for
    /// `collision.allowed_pairs`: shapes that cover the links and never meet cannot make the links
    /// meet, and a pair that sits close at rest (the Panda's links 2 and 4, 15 mm apart at the ready
    /// pose) otherwise makes a controller push them apart while the robot should hold still.
    pub fn sample_self_distances(&self, samples: usize, seed: u64) -> Vec<SampledLinkPair> {
        use rand::{Rng, SeedableRng};
        let g = self.collision();
        let joints = self.arm_joints();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut kin = KinematicsData::new(self);
        let mut x = self.default_state();
        let mut rows = CollisionRows::new(self.nx(), 0);
        let mut dist = vec![f64::INFINITY; g.self_pairs.len()];
        let mut sample = |x: &nalgebra::DVector<f64>, dist: &mut [f64]| {
            self.forward_kinematics(&x.as_slice()[3..], &mut kin);
            rows.self_distances(g, x.as_slice(), &kin, dist);
        };
        // the ready pose first: the pair's distance at rest bounds its minimum
        sample(&x, &mut dist);
        let mut d = vec![0.0; g.self_pairs.len()];
        for _ in 0..samples {
            for (j, joint) in joints.iter().enumerate() {
                x[3 + j] = if joint.lower.is_finite() && joint.upper.is_finite() {
                    rng.gen_range(joint.lower..=joint.upper)
                } else {
                    rng.gen_range(-std::f64::consts::PI..=std::f64::consts::PI)
                };
            }
            sample(&x, &mut d);
            for (m, v) in dist.iter_mut().zip(&d) {
                *m = m.min(*v);
            }
        }
        // by link pair: the closest of its shapes' pairs
        let mut out: Vec<SampledLinkPair> = Vec::new();
        for (p, &(a, b)) in g.self_pairs.iter().enumerate() {
            let (la, lb) = (&g.shapes[a].link_name, &g.shapes[b].link_name);
            match out
                .iter_mut()
                .find(|s| (&s.a == la && &s.b == lb) || (&s.a == lb && &s.b == la))
            {
                Some(s) => s.min_distance_m = s.min_distance_m.min(dist[p]),
                None => out.push(SampledLinkPair {
                    a: la.clone(),
                    b: lb.clone(),
                    min_distance_m: dist[p],
                }),
            }
        }
        out.sort_by(|p, q| p.min_distance_m.total_cmp(&q.min_distance_m));
        out
    }
}
