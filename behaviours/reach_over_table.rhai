// reach_over_table: the EE goes to a point 0.2 m above the table top, 0.25 m in from its near edge, with
// the start orientation (gripper down), and holds it. The base may not reach it alone: the arm has to go
// over the table (its collision shapes against the table's solid). World: table (sim/worlds/table.toml:
// near edge at x = 0.9 m, top at 0.75 m).
import "arm" as arm;

const TABLE_TOP_M = 0.75;
const NEAR_EDGE_X_M = 0.9;
let start = ee();
let target = pose(vec3(NEAR_EDGE_X_M + 0.25, 0.0, TABLE_TOP_M + 0.2), start.rotation);

let b = behaviour("reach_over_table");
// the reach ends when the EE is within 1 cm of the target; not within 10 s, the run fails (a reach that
// ends on time alone would report success wherever the EE is)
b.stage("reach", #{ end_when: ee_error_below(0.01), timeout: 10.0, on_timeout: "abort",
    tasks: [arm::reach(target, 4.0, 1.0)] });
b.stage("hold", #{ duration: 4.0, tasks: [arm::hold_at(target, 1.0)] });
b
