// transition: the paper's task priority transition (Fig. 6). The EE pose is fixed while the base is
// commanded backward; the EE task has priority until 7 s, then the base task. The manipulability
// term is off. The base reference is one line over both stages (previous() keeps its clock).
// World: empty floor. Robot: panda-diffdrive only (the weights below and the lag they give were measured on it, and
// the wheel-speed cost is per wheel of its diff-drive base; `requires_robot` says so to `check`).
//
// Weights (the same for both controllers; `wbmpc experiment transition` runs this file on each):
// - EE hold 1 in both stages; the base line 1 while the EE has priority, 100 after the switch: the
//   priority change is the base task becoming stiff, 100x the EE's.
// - A light wheel-speed cost in both stages (the wheel-velocity task at WHEEL_W: per unit of base
//   speed 200 * WHEEL_W / base weight, i.e. 0.1 after the switch), standing for the effort of moving a
//   heavy base. While the EE has priority it keeps the base near its start (about -0.2 m by 7 s, as in
//   the paper's Fig. 6), so the base lags its line by about 0.5 m when the priority switches. Without
//   it (the earlier version: EE 100 / base 10, then EE 1 / base 100, no wheel cost) the MPC had no
//   reason to spread the catch-up and closed the gap at its wheel-speed limit right at the switch.
requires_robot(["panda-diffdrive"], "the paper's Fig. 6: its weights and the lag they give were measured on the Panda's diff-drive base");

const SWITCH_S = 7.0;
const EE_W = 1.0;
const BASE_W_BEFORE = 1.0;
const BASE_W_AFTER = 100.0;
const WHEEL_W = 0.05;

import "arm" as arm;
import "base" as base;

let b = behaviour("transition");
b.manipulability(0.0);
b.stage("ee_priority", #{
    duration: SWITCH_S,
    tasks: [
        arm::hold_pose(EE_W),
        base::drive_by(vec3(-1.0, 0.0, 0.0), 10.0, BASE_W_BEFORE),
        base::lock(WHEEL_W),
    ],
});
b.stage("base_priority", #{
    duration: 8.0,
    tasks: [
        ee_pose(previous()).weight(EE_W),
        base_position(previous()).weight(BASE_W_AFTER),
        base::lock(WHEEL_W),
    ],
});
b
