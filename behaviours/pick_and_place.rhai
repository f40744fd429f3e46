// pick_and_place: pick an object at A from above, carry it 1 m forward with the arm held still
// relative to the base while the base drives, place it at B and back off. Every moving stage ends
// when the EE has arrived at its stage's target (`ee_error_below` compares with the end of the
// track, not the point moving along it), every gripper stage when the fingers have finished moving.
// World: any with 2 m of free floor ahead of the robot (`empty`). Robot: any with a gripper.
import "arm" as arm;

let down = ee().rotation;                      // the start EE orientation: the gripper points down
let a = pose(base() * vec3(0.9, 0.3, 0.5), down);
let b_point = pose(base() * vec3(1.9, -0.2, 0.5), down);
let above_a = approach(a, 0.12);               // 12 cm back along the gripper's approach axis
let above_b = approach(b_point, 0.12);
let drive_to = base() * vec3(1.0, 0, 0);

let b = behaviour("pick_and_place");
b.stage("above_pick", #{ tasks: [ee_pose(line_to(above_a, 3.0)).weight(10), arm::centre(0.02)],
    end_when: ee_error_below(0.01), timeout: 15 });
b.stage("descend", #{ tasks: [ee_pose(line_to(a, 1.5)).weight(10), arm::centre(0.02)],
    end_when: ee_error_below(0.01), timeout: 10, on_end: close_gripper() });
b.stage("grip", #{ tasks: [ee_pose(hold()).weight(10), wheel_velocity(0).weight(10)],
    end_when: gripper_closed(), timeout: 3 });
b.stage("lift", #{ tasks: [ee_pose(line_to(above_a, 1.5)).weight(10), arm::centre(0.02)],
    end_when: ee_error_below(0.01), timeout: 10 });
// the carry: the EE pose measured relative to the base at the stage start moves with the base
b.stage("carry", #{ tasks: [ee_pose(hold().in_base()).weight(100),
                            base_position(line_to(drive_to, 5.0)).weight(20),
                            base_heading(hold()).weight(5)],
    end_when: base_error_below(0.05), timeout: 20 });
b.stage("over_place", #{ tasks: [ee_pose(line_to(above_b, 2.0)).weight(10), arm::centre(0.02)],
    end_when: ee_error_below(0.01), timeout: 10 });
b.stage("place", #{ tasks: [ee_pose(line_to(b_point, 1.5)).weight(10), arm::centre(0.02)],
    end_when: ee_error_below(0.01), timeout: 10, on_end: open_gripper() });
b.stage("let_go", #{ tasks: [ee_pose(hold()).weight(10), wheel_velocity(0).weight(10)],
    end_when: released(), timeout: 3 });
b.stage("back_off", #{ tasks: [ee_pose(line_to(above_b, 1.5)).weight(10), arm::centre(0.02)],
    end_when: ee_error_below(0.01), timeout: 10 });
b
