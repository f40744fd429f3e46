// reach: the EE goes to a target pose and holds it (the solver issue's target A with the start
// orientation). World: any (no world frames used). Robot: any (the EE frame comes from the robot file).
import "arm" as arm;

let start = ee();                                 // the EE at the robot's start state
let target = pose(vec3(1.3, 0.2, 0.7), start.rotation);

let b = behaviour("reach");
b.stage("reach", #{ duration: 4.0, tasks: [arm::reach(target, 3.0, 1.0)] });
b.stage("hold", #{ duration: 6.0, tasks: [arm::hold_at(target, 1.0)] });
b
