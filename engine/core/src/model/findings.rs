//! `wbmpc model --check`: what a robot file that loads still leaves to defaults or probably gets wrong. Errors
//! (the file cannot be used) are `ModelError`s at load; these are the rest, each naming its field.
use super::robot::{Finding, JointInfo};
use super::robot_file::RobotFile;
use super::urdf::{CollisionShape, KinematicTree};
use std::path::Path;

fn finding(field: impl Into<String>, message: impl Into<String>) -> Finding {
    Finding {
        field: field.into(),
        message: message.into(),
    }
}

pub(crate) fn findings(
    file: &RobotFile,
    tree: &KinematicTree,
    arm: &[JointInfo],
    urdf: &Path,
) -> Vec<Finding> {
    let mut out = Vec::new();
    if file.ready_pose.is_none() {
        out.push(finding(
            "ready_pose",
            "missing: runs start with every arm joint in the middle of its range (the middle can be a \
             singular or a self-colliding pose; give the arm's usual home pose)",
        ));
    }
    if file.collision_spheres.is_empty() && file.collision_capsules.is_empty() {
        out.push(finding(
            "collision_spheres",
            "none: obstacle and self-collision avoidance do not see the robot (give spheres or capsules \
             covering the base and the arm; `wbmpc model --collision` proposes them)",
        ));
    }
    if file.gripper.is_none() {
        out.push(finding(
            "gripper",
            "none: behaviours that open or close a gripper are refused for this robot",
        ));
    }
    if file.sim.arm_kp.is_none() {
        out.push(finding(
            "sim.arm_kp",
            "not given: the simulator derives the arm gains from the link inertias at the ready pose \
             (docs/robots.md; the rule is default_arm_gains in sim/wbmpc_sim/physics.py)",
        ));
    }
    if file.sim.caster_links.is_none() {
        out.push(finding(
            "sim.caster_links",
            "not given: the simulator makes frictionless every link fixed to the base whose collision shape \
             touches the floor",
        ));
    }
    for w in file.base.wheel_joints.iter().flatten() {
        if let Some(j) = tree.joint_index(w) {
            let link = &tree.links[tree.joints[j].child_link];
            if !matches!(link.collision, CollisionShape::Round(_)) {
                out.push(finding(
                    "base.wheel_radius_m",
                    format!(
                        "wheel '{w}' (link '{}') has no cylinder or sphere collision in {}: its radius cannot \
                         be checked against wheel_radius_m",
                        link.name,
                        urdf.display()
                    ),
                ));
            }
        }
    }
    for a in arm {
        if a.effort <= 0.0 {
            out.push(finding(
                format!("joint '{}' <limit effort>", a.name),
                "is 0: the simulator clips the joint's torque to 0, so the arm cannot hold itself up",
            ));
        }
    }
    for l in &tree.links {
        let [a, b, c] = l.principal_inertia;
        let tol = 1e-12 + 1e-9 * (a + b + c);
        if l.mass > 0.0 && (a > b + c + tol || b > a + c + tol || c > a + b + tol) {
            out.push(finding(
                format!("link '{}' <inertia>", l.name),
                format!(
                    "principal moments ({a:.3e}, {b:.3e}, {c:.3e}) kg m^2 break the triangle inequality: pybullet \
                     replaces the tensor by zero (\"Bad inertia tensor properties\"), so the simulated link is a \
                     point mass"
                ),
            ));
        }
    }
    out
}
