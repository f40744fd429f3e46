//! What scripts see of the world and the robot: named frames at the start of a run and the arm's
//! ready posture.
use rhai::plugin::*;

/// Frames and robot facts.
#[export_module]
pub(crate) mod frames {
    use crate::api::coerce::{rt, Pose, Res};
    use crate::session::Session;
    use crate::suggest::hint_or_known;
    use rhai::{Array, Dynamic, ImmutableString, NativeCallContext};

    /// A world frame (`door/handle`, `door/hinge`) at the world's start, or a robot link at the
    /// robot's start; an unknown name is an error.
    /// ```rhai
    /// const HINGE = frame("door/hinge");
    /// ```
    #[rhai_fn(return_raw)]
    pub fn frame(ctx: NativeCallContext, name: ImmutableString) -> Res<Pose> {
        let s = Session::of(&ctx)?;
        let world = &s.ctx.world;
        if let Some(f) = world.frame(name.as_str(), &s.world_joints) {
            return Ok(f);
        }
        if let Some(f) = s.ctx.robot.start_frames.get(name.as_str()) {
            return Ok(*f);
        }
        let mut names = world.frame_names();
        names.extend(s.ctx.robot.start_frames.keys().cloned());
        let known = hint_or_known(&name, &names, 12);
        Err(rt(format!("unknown frame '{name}'{known}")))
    }

    /// The arm's ready posture, rad.
    /// ```rhai
    /// let q = ready_pose();
    /// ```
    #[rhai_fn(return_raw)]
    pub fn ready_pose(ctx: NativeCallContext) -> Res<Array> {
        let s = Session::of(&ctx)?;
        Ok(s.ctx
            .robot
            .ready_pose
            .iter()
            .map(|v| Dynamic::from_float(*v))
            .collect())
    }
}
