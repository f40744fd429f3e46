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
    use wbmpc_core::world::Swing;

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

    /// The world's door as numbers a behaviour can size itself by (m, rad, N m; sim/worlds/door.toml
    /// describes each): `width_m` (leaf), `doorway_width_m`, `gap_m`, `thickness_m`, `height_m`,
    /// `handle_height_m`, `handle_offset_m` (bar axis from the latch edge), `handle_standoff_m` (bar
    /// axis from the leaf face), `handle_along_m` (bar axis from the hinge axis, along the leaf),
    /// `latch_edge_m` (latch edge from the hinge axis), `hinge_side` ("left" or "right", seen from
    /// the side the door swings to), `opens` ("ccw" or "cw", seen from above), `open_sign` (+1.0 for
    /// ccw, -1.0 for cw), `closer_stiffness_nm_per_rad`, `closer_damping_nms_per_rad`,
    /// `leaf_inertia_kg_m2` (about the hinge). An error in a world without a door.
    /// ```rhai
    /// const DOOR = door_geometry();
    /// let along = DOOR.latch_edge_m - 0.2;
    /// ```
    #[rhai_fn(return_raw)]
    pub fn door_geometry(ctx: NativeCallContext) -> Res<rhai::Map> {
        let s = Session::of(&ctx)?;
        let d = s.ctx.world.door().ok_or_else(|| {
            rt("door_geometry(): this run's world has no door (pick a world with a [door] table, e.g. --world door)")
        })?;
        let mut m = rhai::Map::new();
        let mut num = |k: &str, v: f64| {
            m.insert(k.into(), Dynamic::from_float(v));
        };
        num("width_m", d.width_m);
        num("doorway_width_m", d.doorway_width_m());
        num("gap_m", d.gap_m);
        num("thickness_m", d.thickness_m);
        num("height_m", d.height_m);
        num("handle_height_m", d.handle_height_m);
        num("handle_offset_m", d.handle_offset_m);
        num("handle_standoff_m", d.handle_standoff_m);
        num("handle_along_m", d.hinge_from_handle_position().x);
        num("latch_edge_m", d.gap_m + d.width_m);
        num("open_sign", d.opens.sign());
        num("closer_stiffness_nm_per_rad", d.closer_stiffness_nm_per_rad);
        num("closer_damping_nms_per_rad", d.closer_damping_nms_per_rad);
        num("leaf_inertia_kg_m2", d.leaf_inertia_about_hinge());
        let (opens, hinge_side) = match d.opens {
            Swing::Ccw => ("ccw", "right"),
            Swing::Cw => ("cw", "left"),
        };
        m.insert("opens".into(), Dynamic::from(ImmutableString::from(opens)));
        m.insert(
            "hinge_side".into(),
            Dynamic::from(ImmutableString::from(hinge_side)),
        );
        Ok(m)
    }

    /// The robot's end-effector frame (the robot file's `[end_effector]`) at the start state: a
    /// robot-independent name for where the gripper is.
    /// ```rhai
    /// let target = ee().moved(vec3(0.3, 0, 0));
    /// ```
    #[rhai_fn(return_raw)]
    pub fn ee(ctx: NativeCallContext) -> Res<Pose> {
        Ok(Session::of(&ctx)?.ctx.robot.world_from_ee_start)
    }

    /// The robot's EE frame relative to its base at the start state: a keypoint for references
    /// that move with the base (`.in_base()`).
    /// ```rhai
    /// let carry = ee_in_base().moved(vec3(0, 0, 0.1));
    /// ```
    #[rhai_fn(return_raw)]
    pub fn ee_in_base(ctx: NativeCallContext) -> Res<Pose> {
        let robot = &Session::of(&ctx)?.ctx.robot;
        Ok(robot.world_from_base_start.inverse() * robot.world_from_ee_start)
    }

    /// The robot's base frame (on the floor) at the start state.
    /// ```rhai
    /// let ahead = base() * vec3(1, 0, 0);
    /// ```
    #[rhai_fn(return_raw)]
    pub fn base(ctx: NativeCallContext) -> Res<Pose> {
        Ok(Session::of(&ctx)?.ctx.robot.world_from_base_start)
    }

    /// A behaviour written for some robots (robot file names) says so and why: on any other robot
    /// it fails to compile with that reason.
    /// ```rhai
    /// requires_robot(["panda-diffdrive"], "the door distances are tuned to the Panda's reach");
    /// ```
    #[rhai_fn(return_raw)]
    pub fn requires_robot(ctx: NativeCallContext, names: Array, why: ImmutableString) -> Res<()> {
        let s = Session::of(&ctx)?;
        let robot = &s.ctx.robot.name;
        let names: Vec<String> = names.iter().map(|n| n.to_string()).collect();
        if names.iter().any(|n| n == robot) {
            return Ok(());
        }
        Err(rt(format!(
            "this behaviour is written for robot {} ({why}); this run's robot is '{robot}'",
            names.join(" or ")
        )))
    }

    /// A behaviour written for a base kind ("diff-drive" or "omni") says so and why: on a robot
    /// with the other kind it fails to compile with that reason.
    /// ```rhai
    /// requires_base("diff-drive", "the wheel-speed cost assumes two wheels");
    /// ```
    #[rhai_fn(return_raw)]
    pub fn requires_base(
        ctx: NativeCallContext,
        kind: ImmutableString,
        why: ImmutableString,
    ) -> Res<()> {
        let s = Session::of(&ctx)?;
        let have = &s.ctx.robot.base_kind;
        if !matches!(kind.as_str(), "diff-drive" | "omni") {
            return Err(rt(format!(
                "requires_base(\"{kind}\"): the base kinds are \"diff-drive\" and \"omni\""
            )));
        }
        if kind.as_str() == have {
            return Ok(());
        }
        Err(rt(format!(
            "this behaviour needs a{} {kind} base ({why}); robot '{}' has a {have} base",
            if kind.starts_with('o') { "n" } else { "" },
            s.ctx.robot.name
        )))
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
