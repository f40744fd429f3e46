// arm: end-effector and arm pieces. Each returns a Task to put in a stage's `tasks: [...]`.
//   import "arm" as arm;
//   b.stage("reach", #{ duration: 5.0, tasks: [arm::reach(target, 4.0, 1.0)] });

/// Reach `target` (a Pose) along a straight line from the EE pose at stage start, in `seconds`,
/// then hold it.  e.g. `arm::reach(pose(vec3(1.3, 0.2, 0.7), rot_rpy(deg(180), 0, 0)), 4.0, 1.0)`
fn reach(target, seconds, weight) {
    ee_pose(line_to(target, seconds)).weight(weight)
}

/// Reach `target` through its pre-grasp pose `distance` m back along the target's z axis (the
/// gripper's approach axis): 60 % of the time to the pre-grasp pose, the rest straight in.
/// e.g. `arm::reach_via_approach(frame("door/handle"), 0.1, 5.0, 100.0)`
fn reach_via_approach(target, distance, seconds, weight) {
    let pre = approach(target, distance);
    ee_pose(hold().line_to(pre, seconds * 0.6).line_to(target, seconds * 0.4)).weight(weight)
}

/// Hold the EE pose measured when the stage starts, in the world: a base that drives pulls against
/// it (to carry the EE with the base, `ee_pose(hold().in_base())`; to keep the arm still, `posture_hold()`).
/// e.g. `arm::hold_pose(100.0)`
fn hold_pose(weight) {
    ee_pose(hold()).weight(weight)
}

/// Hold a fixed EE pose.  e.g. `arm::hold_at(frame("door/handle"), 100.0)`
fn hold_at(target, weight) {
    ee_pose(hold(target)).weight(weight)
}

/// Move the EE along a straight line by `displacement` (Vec3, world frame) in `seconds`, keeping
/// its orientation.  e.g. `arm::follow_line(vec3(0, 0.3, 0), 3.0, 10.0)`
fn follow_line(displacement, seconds, weight) {
    ee_pose(line_by(displacement, seconds)).weight(weight)
}

/// Retract the arm to its ready posture (give the EE task no weight in that stage).
/// e.g. `arm::retract(10.0)`
fn retract(weight) {
    posture("ready").weight(weight)
}

/// Keep the arm's joints near its ready posture, at a weight low enough to leave the EE task almost
/// untouched away from the edge of the arm's reach (a posture task named `joint_centre`, Q = 10 I;
/// near full stretch it pulls the EE back by centimetres: lower it, or raise the EE task's weight). With an EE task alone the 7-DoF arm
/// drifts along its self-motion toward joint limits; this resolves the redundancy towards the ready
/// posture. A retracting stage does not need it (`arm::retract` pulls to the same posture, harder).
/// e.g. `arm::centre(0.02)`
fn centre(weight) {
    posture("ready").named("joint_centre").weight(weight)
}
