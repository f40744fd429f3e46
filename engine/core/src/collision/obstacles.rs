//! `Obstacles`: the world's solids the collision constraints keep the robot away from this tick, each with
//! its world-axis-aligned bounding box for the broad phase. Refilled between ticks without reallocating.
use super::geometry::Solid;
use nalgebra::Point3;

#[derive(Clone, Debug, Default)]
pub struct Obstacles {
    solids: Vec<Solid>,
    aabbs: Vec<(Point3<f64>, Point3<f64>)>,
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
    }
    pub fn push(&mut self, solid: Solid) {
        self.aabbs.push(solid.aabb());
        self.solids.push(solid);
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
