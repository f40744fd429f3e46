// door_tools: keypoints of a hinged door computed from the world's frames at the world's start (`door/hinge`,
// `door/handle`, `door/leaf`, `door/doorway`, and `door/frame`, the hinge frame of the closed door), so that moving
// or turning the door in the world file moves them; `when_closed` takes a door that starts ajar back to closed.
//   import "door_tools" as door;
//   let a = door::open_sign(HINGE, HANDLE) * deg(60);     // a signed opening angle
//   hinge::swing(HINGE, a, 5.0, 100.0)                     // what the EE does with the handle
// The hinge frame's x runs along the closed leaf, z up; the handle is on the swing side of the leaf.

/// +1 if the door opens counter-clockwise about the hinge's z (seen from above), -1 if clockwise: the
/// handle sits on the swing side.  e.g. `door::open_sign(HINGE, HANDLE)`
fn open_sign(hinge, handle) {
    let d = handle.position - hinge.position;
    if d.dot(hinge.y_axis) >= 0.0 { 1.0 } else { -1.0 }
}

/// The door's opening angle (rad, signed as `handle_at` takes it) in the frames taken at the world's start:
/// the hinge frame `door/hinge` measured from the closed door's hinge frame `door/frame`.
/// e.g. `door::start_angle(frame("door/frame"), frame("door/hinge"))`
fn start_angle(door_frame, hinge) {
    (door_frame.rotation.inverse() * hinge.rotation).yaw
}

/// A door frame taken at the world's start (`door/hinge`, `door/handle`, `door/leaf`) turned back about the
/// hinge axis to where it is with the door closed. A self-closing door that starts ajar (the world's
/// `door.initial_angle_rad`) is shut by its closer within seconds, so that is where the robot will meet it.
/// e.g. `door::when_closed(frame("door/frame"), frame("door/hinge"), frame("door/handle"))`
fn when_closed(door_frame, hinge, f) {
    handle_at(hinge, f, -start_angle(door_frame, hinge))
}

/// The leaf's thickness, from the leaf frame (the leaf box centre) and the hinge frame.
/// e.g. `door::thickness(HINGE, LEAF)`
fn thickness(hinge, leaf) {
    let d = (leaf.position - hinge.position).dot(hinge.y_axis);
    2.0 * if d < 0.0 { -d } else { d }
}

/// The hinge frame turned by `angle` rad (signed) about its z axis: x runs along the leaf opened that far.
/// e.g. `door::hinge_at(HINGE, deg(60))`
fn hinge_at(hinge, angle) {
    pose(hinge.position, rot_axis_angle(vec3(0, 0, 1), angle) * hinge.rotation)
}

/// The handle's grasp frame with the door opened by `angle` rad (signed).  e.g. `door::handle_at(HINGE, HANDLE, a)`
fn handle_at(hinge, handle, angle) {
    let r = rot_axis_angle(vec3(0, 0, 1), angle);
    let p = hinge.position + r * (handle.position - hinge.position);
    pose(p, r * handle.rotation)
}

/// A floor point (Vec2) beside the leaf opened by `angle` (signed): `along` m from the hinge axis along the
/// leaf and `off` m from the hinge-axis plane on the side the leaf closes towards (where the base blocks it).
/// e.g. `door::beside_leaf(HINGE, HANDLE, a, 0.55, 0.27)`
fn beside_leaf(hinge, handle, angle, along, off) {
    let s = open_sign(hinge, handle);
    let h = hinge_at(hinge, angle);
    let p = h.position + h.x_axis * along - h.y_axis * (s * off);
    vec2(p.x, p.y)
}

/// The handle's grasp orientation with the door opened by `angle`, turned by `turn` rad about the frame's own
/// x (vertical) the way that brings the approach axis round the latch edge: a quarter turn points the gripper
/// back along the leaf (at the edge), a half turn at the leaf from its other side.
/// e.g. `door::turned_grip(HINGE, HANDLE, a, deg(90))`
fn turned_grip(hinge, handle, angle, turn) {
    let s = open_sign(hinge, handle);
    handle_at(hinge, handle, angle).rotation * rot_axis_angle(vec3(1, 0, 0), -s * turn)
}

/// An EE pose on the leaf face without the handle, with the door opened by `angle` (signed): `along` m from
/// the hinge axis, `gap` m off the face, `height` m above the floor; z (approach) points at the leaf, x up.
/// e.g. `door::other_side(HINGE, HANDLE, LEAF, a, 0.35, 0.0, 0.9)`
fn other_side(hinge, handle, leaf, angle, along, gap, height) {
    let p = beside_leaf(hinge, handle, angle, along, thickness(hinge, leaf) + gap);
    pose(vec3(p.x, p.y, height), turned_grip(hinge, handle, angle, deg(180)))
}

/// A floor point (Vec2) `radius` m from the hinge axis in the direction the leaf has when opened by `angle`
/// (signed).  e.g. `door::polar(HINGE, HANDLE, s * deg(43), 1.09)`
fn polar(hinge, handle, angle, radius) {
    let h = hinge_at(hinge, angle);
    let p = h.position + h.x_axis * radius;
    vec2(p.x, p.y)
}

/// A point (Vec3, at `height`) past the latch edge of the leaf opened by `angle`: `beyond` m past the edge
/// along the leaf (a via point for moving the EE round the edge).  e.g. `door::past_edge(HINGE, HANDLE, LEAF, a, 0.1, 0.9)`
fn past_edge(hinge, handle, leaf, angle, beyond, height) {
    let h = hinge_at(hinge, angle);
    let edge = (leaf.position - hinge.position).dot(hinge.x_axis) * 2.0;
    let p = h.position + h.x_axis * (edge + beyond);
    vec3(p.x, p.y, height)
}

/// A floor point (Vec2) `distance` m from the doorway centre along the way through (positive: the far side),
/// `lateral` m to the side (along the doorway frame's x).  e.g. `door::through(DOORWAY, HINGE, HANDLE, 0.9, 0.0)`
fn through(doorway, hinge, handle, distance, lateral) {
    let n = doorway.y_axis * (-open_sign(hinge, handle));
    let p = doorway.position + n * distance + doorway.x_axis * lateral;
    vec2(p.x, p.y)
}

/// The unit floor direction (Vec2) through the doorway from the swing side.  e.g. `door::way_through(DOORWAY, HINGE, HANDLE)`
fn way_through(doorway, hinge, handle) {
    let n = doorway.y_axis * (-open_sign(hinge, handle));
    vec2(n.x, n.y)
}
