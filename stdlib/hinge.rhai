// hinge: hinged objects such as doors, whose frames come from the world (`door/hinge`, `door/handle`).
//   import "hinge" as hinge;
//   b.stage("open", #{ duration: 6.0, tasks: [hinge::swing(frame("door/hinge"), deg(-60), 6.0, 100.0)] });

/// Swing what the EE holds about the hinge frame's z axis by `angle` rad in `seconds`, starting from
/// the EE pose at stage start (position and orientation turn together, as a handle does).
/// e.g. `hinge::swing(frame("door/hinge"), deg(-60), 6.0, 100.0)`
fn swing(hinge_frame, angle, seconds, weight) {
    ee_pose(hold().arc_about(hinge_frame, angle, seconds)).weight(weight)
}

/// A condition: the hinge (a world joint) is open past `angle` rad.
/// e.g. `end_when: hinge::opened("door/hinge", deg(50))`
fn opened(joint, angle) {
    joint_above(joint, angle)
}

/// A point `distance` m from the hinge along the hinge frame's x axis, on the floor (Vec2): where to
/// put the base to block or pass a door.  e.g. `base::drive_to(hinge::beside(HINGE, 0.8), 6.0, 50.0)`
fn beside(hinge_frame, distance) {
    let p = hinge_frame.position + hinge_frame.x_axis * distance;
    vec2(p.x, p.y)
}
