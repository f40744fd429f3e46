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

/// Drive the base to a Pose: position along a line and heading turning to the pose's yaw, both at
/// once. Returns two tasks. For an omni base; a diff-drive base cannot turn and drive sideways at
/// once, so a goal whose yaw differs much from the direction of travel is reached slowly or not at
/// all: there, `drive_to` in one stage and `turn_to` in the next.
/// e.g. `tasks: [arm::hold_pose(10.0)] + base::drive_to_pose(goal, 8.0, 50.0)`
fn drive_to_pose(target, seconds, weight) {
    [
        base_position(line_to(target, seconds)).weight(weight),
        base_heading(line_to(target.rotation.yaw, seconds)).weight(weight),
    ]
}

/// Turn the base on the spot to `yaw` (rad, or a Pose: its yaw) in `seconds`, holding its position.
/// Returns two tasks.  e.g. `tasks: [arm::hold_pose(10.0)] + base::turn_to(deg(90), 3.0, 50.0)`
fn turn_to(yaw, seconds, weight) {
    let heading = if type_of(yaw) == "Pose" { yaw.rotation.yaw } else { yaw };
    [
        base_position(hold()).weight(weight),
        base_heading(line_to(heading, seconds)).weight(weight),
    ]
}

/// Drive the base by a world-frame displacement (Vec3) in `seconds`.
/// e.g. `base::drive_by(vec3(-1.0, 0, 0), 10.0, 1.0)` (commanded backward)
fn drive_by(displacement, seconds, weight) {
    base_position(line_by(displacement, seconds)).weight(weight)
}
