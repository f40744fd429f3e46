// door: open a self-closing pull door and drive through it (the paper's Table II, Fig. 7-8).
// World: door (sim/worlds/door.toml: a wall with a doorway and a hinged door that swings toward the robot and
// closes by itself), or any world with such a [door]: leaf 0.8-1.0 m wide, hinged left or right, anywhere and at
// any yaw, with the robot starting on the swing side. Robot: panda-diffdrive only (the distances from door parts below are the
// Panda's reach and its base footprint; `requires_robot` says so to `check`).
//   grasp    the EE reaches the handle along its approach axis while the base goes to a standing point beyond
//            the latch edge, out of the leaf's swing; the gripper closes
//   open     the EE follows the arc about the hinge; the base stands still (zero wheel speeds)
//   block    the EE holds the door while a base task enters at the switching time: a straight line from the
//            predicted base position to a point where the leaf, let go, comes to rest on the base
//   release  the gripper opens, the EE goes round the latch edge to the leaf's other face and pushes the door
//            wide open; the base holds the blocking point (a position task, not zero wheel speeds: the leaf let
//            go shoves a base that only holds its wheels still by 3-10 cm, and the arm then works at its reach
//            limit; docs/tuning.md, "Door behaviour")
//   exit     the base drives into the doorway while the EE holds the door (sliding along the leaf)
//   close    the EE lets the door swing shut behind the base as the base drives on
//   retract  the arm returns to its ready posture; ends when the door is closed and the base is through
// exit, close and retract are the paper's one Exit stage. Unlike Table II, grasp and open also give the base a
// task (a standing point, then zero wheel speeds): left free, the base wanders into the leaf's swing.
// Every stage but retract also keeps the arm's joints near the ready posture at a low weight (arm::centre;
// why and the measured weight window: docs/tuning.md, "Door behaviour").
// Every keypoint comes from the world's door frames and `door_geometry()` (leaf width, handle placement, hinge
// side), so resizing, mirroring, moving or turning the door in the world file moves them
// (`wbmpc experiment door --variants` runs such a set).
import "door_tools" as door;
import "arm" as arm;

requires_robot(["panda-diffdrive"], "its standing points, block pose and posture weights were tuned on the Panda");

// The door may start ajar (the world's door.initial_angle_rad): the frames at the world's start are then those of
// the open leaf, but its closer shuts it within about 4 s (from 5 degrees), before the EE reaches the handle (the
// approach takes 7 s), so every keypoint is taken on the closed door.
const FRAME = frame("door/frame");
const HINGE = door::when_closed(FRAME, frame("door/hinge"), frame("door/hinge"));
const HANDLE = door::when_closed(FRAME, frame("door/hinge"), frame("door/handle"));
const LEAF = door::when_closed(FRAME, frame("door/hinge"), frame("door/leaf"));
const DOORWAY = frame("door/doorway");

const DOOR = door_geometry();    // leaf width, handle placement, hinge side: every distance below is taken from it
const REST_MIN = deg(45.0);    // the leaf, let go, rests on the base at least this far open (REST below)
const HELD = deg(85.0);        // the EE pushes it this far open from the other side
const SHUT = deg(20.0);        // the EE lets go of the closing door here
// Distances that belong to the robot (its base footprint: three 0.3 m spheres along its x, its arm's reach),
// measured from the door part they refer to, so that the door's size and placement move them:
const STAND_PAST = 0.325;      // the standing point, 6 deg short of OPEN: m past the latch edge (out of the leaf's sweep)
const STAND_REACH = 0.415;     // ... and m beyond the handle's arc about the hinge axis (the arm's reach along the arc)
const BLOCK_PAST = 0.10;       // the blocking point: m past the latch edge of the leaf at REST
const BLOCK_OFF = 0.29;        // ... and m off the hinge-axis plane on the side the leaf closes towards
const BASE_BACK = 0.54;        // the blocking base backs towards the wall: its spheres reach 0.2 + 0.3 m behind its
                               // centre, + 4 cm; the blocking point keeps this far from the wall's face
const PUSH_IN = 0.225;         // where the EE first pushes the leaf: m in from the latch edge
const NEAR = 0.35;             // where it holds the leaf last, m from the hinge axis (the base is then in the doorway)
const HEIGHT = DOOR.handle_height_m;   // EE height on the leaf, m
const CENTRE_W = 0.02;         // weight of arm::centre (EE tasks: 100)

let s = DOOR.open_sign;
// The leaf rests on the base at REST, the blocking point BLOCK_PAST past its latch edge and BLOCK_OFF off it; that
// point is (latch edge + BLOCK_PAST) sin(REST) - BLOCK_OFF cos(REST) from the wall's face (the hinge-axis plane).
// A narrow leaf at 45 deg brings it nearer the wall than the base's back reaches (0.80 m leaf: 0.44 m), so the base
// stops short against the wall and the leaf let go shoves it along the wall and shuts; such a leaf rests further
// open instead: the smallest angle at which the point keeps BASE_BACK from the wall.
let block_along = DOOR.latch_edge_m + BLOCK_PAST;
let block_r = (block_along * block_along + BLOCK_OFF * BLOCK_OFF).sqrt();
let REST = max(REST_MIN, (BLOCK_OFF / block_along).atan() + (min(BASE_BACK / block_r, 1.0)).asin());
let OPEN = REST + deg(5.0);    // the EE pulls the door this far open
// Where the base stands to grasp and open: at a fixed distance from the handle's arc, so that the arm meets the
// same arc whatever the leaf's width. A fixed 1.30 m from the hinge axis (the shipped door's) put the base 7 cm
// further from a 0.90 m leaf's arc: along the arc panda_joint6 stayed on its limit and panda_joint5 wound to its
// own (-2.95 rad), and the door stalled at 30 deg. (Setting the base heading there to the shipped door's, in the
// door frame, did not help: the distance is what matters.)
let stand = door::polar(HINGE, HANDLE, s * (OPEN - deg(6.0)), max(DOOR.latch_edge_m + STAND_PAST, DOOR.handle_along_m + STAND_REACH));
let block = door::beside_leaf(HINGE, HANDLE, s * REST, DOOR.latch_edge_m + BLOCK_PAST, BLOCK_OFF); // the leaf, let go, rests on the base
let far = DOOR.latch_edge_m - PUSH_IN;
let at_rest = door::handle_at(HINGE, HANDLE, s * REST);
let edge = pose(door::past_edge(HINGE, HANDLE, LEAF, s * REST, 0.15, HEIGHT), door::turned_grip(HINGE, HANDLE, s * REST, deg(90)));
let push_pre = door::other_side(HINGE, HANDLE, LEAF, s * REST, far, 0.12, HEIGHT);
let push = door::other_side(HINGE, HANDLE, LEAF, s * REST, far, 0.0, HEIGHT);
let held_near = door::other_side(HINGE, HANDLE, LEAF, s * HELD, NEAR, 0.0, HEIGHT);
let entry = door::through(DOORWAY, HINGE, HANDLE, -0.3, 0.04);
let in_doorway = door::through(DOORWAY, HINGE, HANDLE, 0.25, 0.0);
let beyond = door::through(DOORWAY, HINGE, HANDLE, 0.85, 0.0);

let centre = arm::centre(CENTRE_W);

let b = behaviour("door");
b.stage("grasp", #{
    duration: 8.0,
    tasks: [centre, arm::reach_via_approach(HANDLE, 0.12, 7.0, 100.0), base_position(line_to(stand, 6.0)).weight(10.0)],
    on_end: close_gripper(),
});
b.stage("open", #{
    duration: 6.0,
    tasks: [centre, ee_pose(hold().wait(0.5).arc_about(HINGE, s * OPEN, 5.0)).weight(100.0), wheel_velocity(0.0).weight(100.0)],
});
b.stage("block", #{
    duration: 6.0,
    tasks: [centre, ee_pose(previous()).weight(100.0), base_position(line_to(block, 4.0)).weight(50.0)],
});
b.stage("release", #{
    duration: 8.0,
    on_start: open_gripper(),
    tasks: [
        centre,
        ee_pose(hold().wait(0.3).line_to(approach(at_rest, 0.12), 1.2).line_to(edge, 1.5).line_to(push_pre, 1.5)
            .line_to(push, 1.0).arc_about(HINGE, s * (HELD - REST), 2.5)).weight(100.0),
        base_position(previous()).weight(50.0),
    ],
    allow_contact: ["door/leaf"],
});
b.stage("exit", #{
    duration: 7.0,
    tasks: [
        centre,
        ee_pose(hold().line_to(held_near, 6.0)).weight(100.0),
        base_position(line_to(entry, 3.0).line_to(in_doorway, 3.5)).weight(50.0),
    ],
});
b.stage("close", #{
    duration: 4.0,
    tasks: [
        centre,
        ee_pose(hold(held_near).arc_about(HINGE, s * (SHUT - HELD), 4.0)).weight(100.0),
        base_position(line_to(beyond, 5.0)).weight(50.0),
    ],
});
b.stage("retract", #{
    end_when: all([joint_below("door/hinge", 0.03), base_beyond(beyond - door::way_through(DOORWAY, HINGE, HANDLE) * 0.05, door::way_through(DOORWAY, HINGE, HANDLE))]),
    timeout: 10.0,
    tasks: [arm::retract(10.0), base_position(previous()).weight(50.0)],
});
b
