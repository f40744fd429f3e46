//! `WorldJoints`: the joint angles of a world's movable objects (the door hinge), as the simulator
//! reports them each tick; every frame and footprint of the world is a function of them.

/// Joint angles of world objects by name, e.g. ("door/hinge", 0.5). A joint not listed is at its rest angle (0).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorldJoints {
    angles: Vec<(String, f64)>,
}

impl WorldJoints {
    pub fn new() -> Self {
        Self::default()
    }
    /// Build from (name, angle) pairs as the simulator reports them.
    pub fn from_pairs(pairs: &[(String, f64)]) -> Self {
        Self {
            angles: pairs.to_vec(),
        }
    }
    /// Set (or add) one joint angle, rad.
    pub fn set(&mut self, name: &str, angle_rad: f64) {
        match self.angles.iter_mut().find(|(n, _)| n == name) {
            Some((_, a)) => *a = angle_rad,
            None => self.angles.push((name.to_string(), angle_rad)),
        }
    }
    /// Update the angles in place from the simulator's pairs (no allocation once every name is known).
    pub fn update_from(&mut self, pairs: &[(String, f64)]) {
        for (name, angle) in pairs {
            self.set(name, *angle);
        }
    }
    pub fn get(&self, name: &str) -> Option<f64> {
        self.angles.iter().find(|(n, _)| n == name).map(|(_, a)| *a)
    }
    pub fn as_slice(&self) -> &[(String, f64)] {
        &self.angles
    }
    /// The angle of `name`, or 0 (rest) when not listed.
    pub(super) fn angle(&self, name: &str) -> f64 {
        self.get(name).unwrap_or(0.0)
    }
}

impl From<&[(String, f64)]> for WorldJoints {
    fn from(pairs: &[(String, f64)]) -> Self {
        Self::from_pairs(pairs)
    }
}
