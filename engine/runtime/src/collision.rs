//! `CollisionWorld`: the obstacles the controller's collision constraints see this tick: the world's
//! solids where its joints are now (the door leaf at its measured angle), those the running stage lets the
//! robot touch (`allow_contact`) marked touchable: the base and the gripper have no constraint against them,
//! the arm's other links keep theirs. The session applies both; a host never filters solids.
use nalgebra::DVector;
use wbmpc_core::collision::{CollisionRows, Obstacles, PairRef, Solid};
use wbmpc_core::model::{KinematicsData, RobotModel};
use wbmpc_core::world::{World, WorldJoints};

pub struct CollisionWorld {
    world: Option<World>,
    /// the name of each of the world's solids, parallel to what `World::solids_into` makes
    names: Vec<String>,
    /// the names of the solids the constraints see now, parallel to `obstacles`
    active: Vec<String>,
    joints: WorldJoints,
    solids: Vec<Solid>,
    obstacles: Obstacles,
    /// buffers for `clearance`
    rows: Option<CollisionRows>,
}

impl CollisionWorld {
    /// The obstacles of `world`.
    pub fn of_world(world: &World) -> Self {
        let joints = world.initial_joints();
        let names = world.solid_names();
        let mut c = CollisionWorld {
            active: Vec::new(),
            names,
            world: Some(world.clone()),
            joints,
            solids: Vec::new(),
            obstacles: Obstacles::default(),
            rows: None,
        };
        c.update(&[], &[]);
        c
    }
    /// Fixed obstacles without names (nothing can be allowed; world joints are ignored).
    pub fn fixed(obstacles: Obstacles) -> Self {
        CollisionWorld {
            world: None,
            names: Vec::new(),
            active: Vec::new(),
            joints: WorldJoints::new(),
            solids: Vec::new(),
            obstacles,
            rows: None,
        }
    }
    /// No obstacles.
    pub fn empty() -> Self {
        Self::fixed(Obstacles::default())
    }

    /// The names obstacles go by in `allow_contact` (empty for fixed obstacles).
    pub fn obstacle_names(&self) -> &[String] {
        &self.names
    }

    /// Place the world's moving solids at the measured joint angles; the base and gripper may touch the
    /// objects `allowed` names (the other links are still kept away from them).
    /// No allocation once the buffers have grown.
    pub fn update(&mut self, world_joints: &[(String, f64)], allowed: &[String]) {
        let Some(world) = &self.world else {
            return;
        };
        self.joints.update_from(world_joints);
        world.solids_into(&self.joints, &mut self.solids);
        self.obstacles.clear();
        self.active.clear();
        for (i, solid) in self.solids.iter().enumerate() {
            let name = &self.names[i];
            self.obstacles
                .push_as(solid.clone(), allowed.contains(name));
            match self.active.get_mut(self.obstacles.len() - 1) {
                Some(slot) => slot.clone_from(name),
                None => self.active.push(name.clone()),
            }
        }
        self.active.truncate(self.obstacles.len());
    }

    /// The obstacles the constraints are built from.
    pub fn obstacles(&self) -> &Obstacles {
        &self.obstacles
    }

    /// The name of obstacle `i` of `obstacles()` ("obstacle i" for fixed obstacles).
    pub fn obstacle_name(&self, i: usize) -> String {
        self.active
            .get(i)
            .cloned()
            .unwrap_or_else(|| format!("obstacle {i}"))
    }

    /// The two sides of `pair` in words: the robot's shape ("panda_link6[1]") and the obstacle in
    /// quotes ("'table'") or the robot's other shape ("the robot's own panda_hand[0]").
    pub fn pair_names(&self, model: &RobotModel, pair: PairRef) -> (String, String) {
        let g = model.collision();
        match pair {
            PairRef::World { shape, solid } => {
                (g.label(shape), format!("'{}'", self.obstacle_name(solid)))
            }
            PairRef::Robot { a, b } => (g.label(a), format!("the robot's own {}", g.label(b))),
        }
    }

    /// The number of obstacles the constraints see now.
    pub fn n_obstacles(&self) -> usize {
        self.obstacles.len()
    }

    /// Smallest signed distance between the robot's collision shapes at `x` and the obstacles the
    /// constraints see, or between two of its self-checked shapes, m (+inf without pairs), with the
    /// pair. Runs the forward kinematics into `kin`.
    pub fn clearance(
        &mut self,
        model: &RobotModel,
        x: &DVector<f64>,
        kin: &mut KinematicsData,
    ) -> (f64, Option<PairRef>) {
        if x.len() != model.nx() || x.iter().any(|v| !v.is_finite()) {
            return (f64::INFINITY, None);
        }
        model.forward_kinematics(&x.as_slice()[3..], kin);
        let rows = self
            .rows
            .get_or_insert_with(|| CollisionRows::new(model.nx(), 0));
        rows.clearance(model.collision(), x.as_slice(), kin, &self.obstacles)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn world(text: &str) -> World {
        World::from_toml_str(text, Path::new("test.toml")).expect("world")
    }

    #[test]
    fn allowed_obstacles_become_touchable_and_come_back() {
        let w = world(
            r#"
format = 1
name = "two"
[[boxes]]
name = "crate"
center_xy_m = [2.0, 0.0]
size_m = [0.5, 0.5, 0.5]
[[boxes]]
name = "table"
center_xy_m = [-2.0, 0.0]
size_m = [1.0, 0.6, 0.8]
"#,
        );
        let mut c = CollisionWorld::of_world(&w);
        assert_eq!(c.n_obstacles(), 2);
        assert_eq!(
            c.obstacle_names(),
            ["crate".to_string(), "table".to_string()]
        );
        c.update(&[], &["crate".to_string()]);
        // the crate stays (the arm keeps away from it), touchable by the base and the gripper
        assert_eq!(c.n_obstacles(), 2);
        assert_eq!(c.obstacle_name(0), "crate");
        assert!(c.obstacles().touchable(0) && !c.obstacles().touchable(1));
        c.update(&[], &[]);
        assert_eq!(c.n_obstacles(), 2);
        assert!(!c.obstacles().touchable(0));
    }
}
