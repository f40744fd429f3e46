//! `CollisionWorld`: the obstacles the controller's collision constraints see this tick: the world's
//! shapes where its joints are now (the door leaf at its measured angle), less the obstacles the running
//! stage lets the robot touch (`allow_contact`). The session applies both; a host never filters shapes.
use nalgebra::DVector;
use wbmpc_core::model::{KinematicsData, RobotModel};
use wbmpc_core::ocp::{DistanceField, ShapeField};
use wbmpc_core::world::{World, WorldJoints};

pub struct CollisionWorld {
    world: Option<World>,
    /// the name of each of the world's shapes, parallel to what `World::shapes_2d_into` makes
    names: Vec<String>,
    /// the names of the shapes the constraints see now, parallel to `field.shapes`
    active: Vec<String>,
    joints: WorldJoints,
    field: ShapeField,
}

impl CollisionWorld {
    /// The obstacles of `world`.
    pub fn of_world(world: &World) -> Self {
        let joints = world.initial_joints();
        let mut field = ShapeField::default();
        world.shapes_2d_into(&joints, &mut field.shapes);
        let names = world.shape_names();
        CollisionWorld {
            active: names.clone(),
            names,
            world: Some(world.clone()),
            joints,
            field,
        }
    }
    /// Fixed obstacles without names (nothing can be allowed; world joints are ignored).
    pub fn fixed(field: ShapeField) -> Self {
        CollisionWorld {
            world: None,
            names: Vec::new(),
            active: Vec::new(),
            joints: WorldJoints::new(),
            field,
        }
    }
    /// No obstacles.
    pub fn empty() -> Self {
        Self::fixed(ShapeField::default())
    }

    /// The names obstacles go by in `allow_contact` (empty for fixed fields).
    pub fn obstacle_names(&self) -> &[String] {
        &self.names
    }

    /// Place the world's moving shapes at the measured joint angles and leave out `allowed`.
    /// No allocation once the buffers have grown.
    pub fn update(&mut self, world_joints: &[(String, f64)], allowed: &[String]) {
        let Some(world) = &self.world else {
            return;
        };
        self.joints.update_from(world_joints);
        world.shapes_2d_into(&self.joints, &mut self.field.shapes);
        self.active.clone_from(&self.names);
        if allowed.is_empty() || self.names.len() != self.field.shapes.len() {
            return;
        }
        let mut keep = 0;
        for (i, name) in self.names.iter().enumerate() {
            if !allowed.contains(name) {
                self.field.shapes.swap(keep, i);
                self.active.swap(keep, i);
                keep += 1;
            }
        }
        self.field.shapes.truncate(keep);
        self.active.truncate(keep);
    }

    /// The field the constraints are built from.
    pub fn field(&self) -> &dyn DistanceField {
        &self.field
    }

    /// The obstacles the constraints see now, with their names ("obstacle i" in a fixed field).
    pub fn named_shapes(&self) -> impl Iterator<Item = (String, &wbmpc_core::world::Shape2)> {
        self.field.shapes.iter().enumerate().map(|(i, s)| {
            let name = self
                .active
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("obstacle {i}"));
            (name, s)
        })
    }

    /// The number of obstacles the constraints see now.
    pub fn n_obstacles(&self) -> usize {
        self.field.shapes.len()
    }

    /// Smallest distance between a collision circle of the robot at `x` and the obstacles the
    /// constraints see, m (+inf without obstacles).
    pub fn clearance(&self, model: &RobotModel, x: &DVector<f64>, kin: &mut KinematicsData) -> f64 {
        if self.field.shapes.is_empty() || x.len() != model.nx() {
            return f64::INFINITY;
        }
        model.forward_kinematics(&x.as_slice()[3..], kin);
        let mut best = f64::INFINITY;
        for (i, c) in model.collision_circles().iter().enumerate() {
            let p = model.collision_circle_center(x.as_slice(), i, kin);
            let (d, _) = self
                .field
                .distance_and_gradient(&nalgebra::Point2::new(p.x, p.y));
            best = best.min(d - c.radius);
        }
        best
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
    fn allowed_obstacles_leave_the_field_and_come_back() {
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
        assert_eq!(c.n_obstacles(), 1);
        let (d, _) = c
            .field()
            .distance_and_gradient(&nalgebra::Point2::new(2.0, 0.0));
        assert!(d > 3.0, "only the table is left: {d}");
        c.update(&[], &[]);
        assert_eq!(c.n_obstacles(), 2);
    }
}
