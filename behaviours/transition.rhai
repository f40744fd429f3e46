// transition: the paper's task priority transition (Fig. 6). The EE pose is fixed while the base is
// commanded backward; the EE task has priority until 7 s, then the base task. The manipulability
// term is off. The base reference is one line over both stages (previous() keeps its clock).
// World: empty floor. Robot: panda-diffdrive.
import "arm" as arm;
import "base" as base;

const SWITCH_S = 7.0;
let b = behaviour("transition");
b.manipulability(0.0);
b.stage("ee_priority", #{
    duration: SWITCH_S,
    tasks: [arm::hold_pose(100.0), base::drive_by(vec3(-1.0, 0.0, 0.0), 10.0, 1.0)],
});
b.stage("base_priority", #{
    duration: 8.0,
    tasks: [ee_pose(previous()).weight(1.0), base_position(previous()).weight(100.0)],
});
b
