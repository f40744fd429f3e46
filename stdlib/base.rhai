// base: mobile-base pieces. Each returns a Task (or an array of tasks: join with `+`).
//   import "base" as base;
//   tasks: [arm::hold_pose(100.0), base::lock(10.0)]

/// Lock the base: zero wheel speeds (the paper's "lock the base" task).  e.g. `base::lock(100.0)`
fn lock(weight) {
    wheel_velocity(0.0).weight(weight)
}

/// Drive the base to `target` (Vec2, Vec3 or Pose: its x, y) along a straight line from where it
/// is at stage start, in `seconds`.  e.g. `base::drive_to(vec2(2.0, 0.0), 8.0, 50.0)`
fn drive_to(target, seconds, weight) {
    base_position(line_to(target, seconds)).weight(weight)
}

/// Drive the base to a Pose: position along a line and heading turning to the pose's yaw.
/// Returns two tasks.  e.g. `tasks: [arm::hold_pose(10.0)] + base::drive_to_pose(goal, 8.0, 50.0)`
fn drive_to_pose(target, seconds, weight) {
    [
        base_position(line_to(target, seconds)).weight(weight),
        base_heading(line_to(target.rotation.yaw, seconds)).weight(weight),
    ]
}

/// Drive the base by a world-frame displacement (Vec3) in `seconds`.
/// e.g. `base::drive_by(vec3(-1.0, 0, 0), 10.0, 1.0)` (commanded backward)
fn drive_by(displacement, seconds, weight) {
    base_position(line_by(displacement, seconds)).weight(weight)
}
