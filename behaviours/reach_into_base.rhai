// reach_into_base: the EE is commanded into the robot's own chassis (0.25 m ahead of the base centre,
// 0.3 m above the floor) and held there, the wheels held still. Self-collision keeps the arm out: it stops
// short, above the base.
// World: any. Robot: a base whose chassis covers that point (panda-diffdrive, panda-omni).
import "arm" as arm;
import "base" as base;

let start = ee();
let target = pose(vec3(0.25, 0.0, 0.3), start.rotation);

let b = behaviour("reach_into_base");
b.stage("reach", #{ duration: 4.0, tasks: [arm::reach(target, 3.0, 1.0), base::lock(100.0)] });
b.stage("hold", #{ duration: 3.0, tasks: [arm::hold_at(target, 1.0), base::lock(100.0)] });
b
