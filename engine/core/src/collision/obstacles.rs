//! `Obstacles`: the world's solids the collision constraints keep the robot away from this tick, each with
//! its world-axis-aligned bounding box for the broad phase, and whether the robot's base and gripper may
//! touch it (a stage's `allow_contact`: only the arm's other links are kept away from such a solid).
//! Refilled between ticks without reallocating.
use super::geometry::Solid;
use nalgebra::Point3;

#[derive(Clone, Debug, Default)]
pub struct Obstacles {
    solids: Vec<Solid>,
    aabbs: Vec<(Point3<f64>, Point3<f64>)>,
    touchable: Vec<bool>,
}

impl Obstacles {
    pub fn new(solids: Vec<Solid>) -> Self {
        let mut o = Obstacles::default();
        for s in solids {
            o.push(s);
        }
        o
    }
    pub fn clear(&mut self) {
        self.solids.clear();
        self.aabbs.clear();
        self.touchable.clear();
    }
    /// A solid every robot shape keeps away from.
    pub fn push(&mut self, solid: Solid) {
        self.push_as(solid, false);
    }
    /// A solid the base and gripper may touch (`touchable`), or not.
    pub fn push_as(&mut self, solid: Solid, touchable: bool) {
        self.aabbs.push(solid.aabb());
        self.solids.push(solid);
        self.touchable.push(touchable);
    }
    /// Whether the shapes of the base and gripper (`RobotGeometry::may_touch_allowed`) may touch solid `i`.
    pub fn touchable(&self, i: usize) -> bool {
        self.touchable[i]
    }
    pub fn solids(&self) -> &[Solid] {
        &self.solids
    }
    /// The bounding box (min, max) of solid `i`.
    pub fn aabb(&self, i: usize) -> &(Point3<f64>, Point3<f64>) {
        &self.aabbs[i]
    }
    pub fn len(&self) -> usize {
        self.solids.len()
    }
    pub fn is_empty(&self) -> bool {
        self.solids.is_empty()
    }
}
