//! Why a solve failed: the likely cause, read from the problem at the measured state x0 when a QP
//! fails: a constraint x0 already violates (a collision circle inside an obstacle, a joint outside
//! its limits or its margin) or task weights far enough apart to make the QP ill-conditioned.
use crate::collision::CollisionWorld;
use nalgebra::DVector;
use wbmpc_core::collision::{CollisionRows, PairRef};
use wbmpc_core::model::{KinematicsData, RobotModel};
use wbmpc_core::ocp::problem::RobotBounds;
use wbmpc_core::ocp::{HorizonParams, TaskId};

/// Positive weights further apart than this (max / min over a knot) make the QP ill-conditioned.
const WEIGHT_SPREAD_MAX: f64 = 1e8;

/// The likely causes of a failed solve at `x`, most telling first (empty when none is found).
pub fn likely_causes(
    model: &RobotModel,
    collision: &CollisionWorld,
    params: &HorizonParams,
    task_names: &[String],
    x: &DVector<f64>,
    kin: &mut KinematicsData,
) -> Vec<String> {
    let mut causes = Vec::new();
    if x.len() != model.nx() {
        return causes;
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        causes.push(format!(
            "the measured state's entry {i} ({}) is {}",
            model
                .state_names()
                .get(i)
                .map_or("?".to_string(), |s| s.clone()),
            x[i]
        ));
        return causes;
    }
    // collision shapes already closer than the margin: the constraint d >= margin cannot hold at knot 0
    model.forward_kinematics(&x.as_slice()[3..], kin);
    let g = model.collision();
    let mut rows = CollisionRows::new(model.nx(), 2 * (g.shapes.len() + g.self_pairs.len()).max(1));
    let obstacles = collision.obstacles();
    let near = rows.evaluate(model, g, x.as_slice(), kin, obstacles, g.max_margin());
    for row in near.iter().filter(|r| r.distance < g.margin_for(r.pair)) {
        let depth = -row.distance;
        let (what, other) = match row.pair {
            PairRef::World { shape, solid } => (
                g.label(shape),
                format!("'{}'", collision.obstacle_name(solid)),
            ),
            PairRef::Robot { a, b } => (g.label(a), format!("the robot's own {}", g.label(b))),
        };
        causes.push(if depth > 0.0 {
            format!("collision shape {what} is {depth:.3} m inside {other} at the measured state")
        } else {
            format!(
                "collision shape {what} is {:.3} m from {other} at the measured state, within the margin {} m",
                row.distance,
                g.margin_for(row.pair)
            )
        });
    }
    let bounds = RobotBounds::of(model);
    for (j, joint) in model.arm_joints().iter().enumerate() {
        let q = x[3 + j];
        if q < joint.lower || q > joint.upper {
            let by = (joint.lower - q).max(q - joint.upper);
            causes.push(format!(
                "{} is outside its limits [{:.3}, {:.3}] rad by {by:.3} rad ({q:.3} rad)",
                joint.name, joint.lower, joint.upper
            ));
        } else if q < bounds.q_lo[j] || q > bounds.q_hi[j] {
            causes.push(format!(
                "{} is within the robot's limit margin ({} rad) of its limits [{:.3}, {:.3}] rad ({q:.3} rad)",
                joint.name,
                model.position_margin(),
                joint.lower,
                joint.upper
            ));
        }
    }
    // weights many orders apart at one knot
    let w = &params.weights;
    let knots = (0..w.n_tasks())
        .map(|i| w.row(TaskId(i)).len())
        .max()
        .unwrap_or(0);
    for k in 0..knots {
        let positive = (0..w.n_tasks())
            .filter_map(|i| w.row(TaskId(i)).get(k).map(|v| (i, *v)))
            .filter(|(_, v)| *v > 0.0);
        let (mut lo, mut hi) = ((usize::MAX, f64::INFINITY), (usize::MAX, 0.0));
        for (i, v) in positive {
            if v < lo.1 {
                lo = (i, v);
            }
            if v > hi.1 {
                hi = (i, v);
            }
        }
        if lo.0 != usize::MAX && hi.1 / lo.1 > WEIGHT_SPREAD_MAX {
            let name = |i: usize| task_names.get(i).map_or("?", |s| s.as_str());
            causes.push(format!(
                "task weights {:.1e} ('{}') and {:.1e} ('{}') at knot {k} are {:.0e} apart: the QP is ill-conditioned",
                hi.1,
                name(hi.0),
                lo.1,
                name(lo.0),
                hi.1 / lo.1
            ));
            break;
        }
    }
    causes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{run_to_end, ReachTarget, RunOptions, Session, SessionSettings};
    use std::sync::Arc;
    use wbmpc_core::world::World;
    use wbmpc_sim::KinematicSim;

    fn panda() -> Arc<RobotModel> {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        Arc::new(RobotModel::resolve("panda-diffdrive", &robots).expect("robot"))
    }

    /// A crate over the robot's start (the base at the origin).
    fn crate_at_start() -> World {
        let text = r#"
format = 1
name = "boxed"
[[boxes]]
name = "crate"
center_xy_m = [0.0, 0.0]
size_m = [0.6, 0.6, 0.5]
"#;
        World::from_toml_str(text, std::path::Path::new("boxed.toml")).expect("world")
    }

    fn session(model: &Arc<RobotModel>, world: &World) -> Session {
        Session::with_source(
            model.clone(),
            CollisionWorld::of_world(world),
            Box::new(ReachTarget::new([1.0, 0.4, 0.8], false, 2.0, 0.0, 0.01)),
            SessionSettings::default(),
        )
        .expect("session")
    }

    #[test]
    fn a_robot_inside_a_box_and_a_joint_past_its_limit_are_named() {
        let model = panda();
        let world = crate_at_start();
        let s = session(&model, &world);
        let mut kin = KinematicsData::new(&model);
        let mut x = model.default_state();
        let upper = model.arm_joints()[3].upper;
        x[3 + 3] = upper + 0.1;
        let causes = likely_causes(
            &model,
            &CollisionWorld::of_world(&world),
            s.params(),
            s.task_names(),
            &x,
            &mut kin,
        );
        let all = causes.join("\n");
        assert!(
            all.contains("base_link[0] is") && all.contains("inside 'crate' at the measured state"),
            "{all}"
        );
        assert!(all.contains("panda_joint4 is outside its limits"), "{all}");
        assert!(all.contains("by 0.100 rad"), "{all}");
        // nothing wrong: nothing named
        let free = likely_causes(
            &model,
            &CollisionWorld::empty(),
            s.params(),
            s.task_names(),
            &model.default_state(),
            &mut kin,
        );
        assert!(free.is_empty(), "{free:?}");
    }

    /// Regression: a robot that started inside a box got "QP primalinfeasible" and no cause.
    #[test]
    fn a_failed_solve_at_a_start_inside_a_box_names_the_box() {
        let model = panda();
        let world = crate_at_start();
        let mut s = session(&model, &world);
        let mut sim = KinematicSim::new(model.clone(), 10);
        let out = run_to_end(
            &mut s,
            &mut sim,
            RunOptions {
                max_duration_s: 1.0,
                ..RunOptions::default()
            },
            &mut |_| {},
        )
        .expect("run");
        let notes = out.metrics.diagnostics.join("\n");
        assert!(out.metrics.solver_failures > 0, "{notes}");
        assert!(notes.contains("likely cause: collision shape"), "{notes}");
        assert!(
            notes.contains("inside 'crate' at the measured state"),
            "{notes}"
        );
    }
}
