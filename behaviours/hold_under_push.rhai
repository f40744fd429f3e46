// hold_under_push: the paper's disturbance experiment (Fig. 5). The EE holds the pose it has at the
// start while external pushes are applied; the base has no reference and moves as it must.
// World: empty floor. Robot: any (the pushes of `wbmpc experiment disturbance` land on the base and the hand by role).
// reject_disturbances: the MPC estimates how much slower than commanded the arm's joints move (a push
// holding them back) and commands that much more; nothing here pushes against a constraint on purpose.
import "arm" as arm;

let b = behaviour("hold_under_push");
b.stage("hold", #{ duration: 20.0, tasks: [arm::hold_pose(1.0)], reject_disturbances: true });
b
