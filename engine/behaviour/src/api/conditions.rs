//! Conditions: the predicates that end a stage (`end_when`) or start the next (`start: when(...)`),
//! checked once per tick by the runner.
use crate::api::coerce::{finite, rt, type_of, Res};
use crate::defs::CondDef;
use crate::session::Session;
use crate::suggest::hint_or_known;
use rhai::plugin::*;
use rhai::{Array, Dynamic, NativeCallContext};

/// Conditions.
#[export_module]
pub(crate) mod conditions {
    use super::{cond_list, cond_of, world_joint_value};
    use crate::api::coerce::{non_negative, point2_of, positive, rt, Condition, Res};
    use crate::defs::{CondDef, StartWhen};
    use crate::plan::Condition as Check;
    use rhai::{Array, Dynamic, ImmutableString, NativeCallContext};

    /// The EE is within `m` (and `rad`) of the stage's EE target: the end value of its track (where a
    /// `line_to` goes, not the point moving along it), so it holds once the EE has arrived.
    /// ```rhai
    /// end_when: ee_error_below(0.01)
    /// ```
    #[rhai_fn(name = "ee_error_below", return_raw)]
    pub fn ee_error_below(m: Dynamic) -> Res<Condition> {
        Ok(CondDef::EeError {
            position_m: positive(&m, "ee_error_below distance")?,
            rotation_rad: f64::INFINITY,
            moving: false,
        })
    }
    #[rhai_fn(name = "ee_error_below", return_raw)]
    pub fn ee_error_and_angle_below(m: Dynamic, rad: Dynamic) -> Res<Condition> {
        Ok(CondDef::EeError {
            position_m: positive(&m, "ee_error_below distance")?,
            rotation_rad: positive(&rad, "ee_error_below angle")?,
            moving: false,
        })
    }
    /// The EE is within `m` (and `rad`) of the stage's moving EE reference now (how well it follows
    /// its track). Negated in `abort_when`, it fails the behaviour when a wipe falls behind (in
    /// `end_when` it would only end the stage early, and the run would go on).
    /// ```rhai
    /// abort_when: negate(tracking_error_below(0.05))
    /// ```
    #[rhai_fn(name = "tracking_error_below", return_raw)]
    pub fn tracking_error_below(m: Dynamic) -> Res<Condition> {
        Ok(CondDef::EeError {
            position_m: positive(&m, "tracking_error_below distance")?,
            rotation_rad: f64::INFINITY,
            moving: true,
        })
    }
    #[rhai_fn(name = "tracking_error_below", return_raw)]
    pub fn tracking_error_and_angle_below(m: Dynamic, rad: Dynamic) -> Res<Condition> {
        Ok(CondDef::EeError {
            position_m: positive(&m, "tracking_error_below distance")?,
            rotation_rad: positive(&rad, "tracking_error_below angle")?,
            moving: true,
        })
    }
    /// Every track of the stage has reached its end value (the stage's references stand still).
    /// ```rhai
    /// end_when: all([track_done(), ee_error_below(0.01)])
    /// ```
    pub fn track_done() -> Condition {
        CondDef::Plain(Check::TrackDone)
    }
    /// The base is within `m` of the stage's base target: the end value of its track.
    /// ```rhai
    /// end_when: base_error_below(0.05)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn base_error_below(m: Dynamic) -> Res<Condition> {
        Ok(CondDef::BaseError {
            m: positive(&m, "base_error_below distance")?,
        })
    }
    /// The base is within `m` of a point.
    /// ```rhai
    /// end_when: base_near(vec2(2, 0), 0.1)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn base_near(point: Dynamic, m: Dynamic) -> Res<Condition> {
        Ok(CondDef::Plain(Check::BaseNear {
            point: point2_of(&point, "base_near point")?,
            tolerance_m: positive(&m, "base_near tolerance")?,
        }))
    }
    /// The base has crossed the line through `point`, going along `direction`.
    /// ```rhai
    /// end_when: base_beyond(vec2(1, 0), vec2(1, 0))
    /// ```
    #[rhai_fn(return_raw)]
    pub fn base_beyond(point: Dynamic, direction: Dynamic) -> Res<Condition> {
        let normal = point2_of(&direction, "base_beyond direction")?;
        if normal.norm() < 1e-12 {
            return Err(rt("base_beyond direction must not be zero"));
        }
        Ok(CondDef::Plain(Check::BaseBeyond {
            point: point2_of(&point, "base_beyond point")?,
            normal: normal.normalize(),
        }))
    }
    /// A world joint (e.g. the door hinge angle) is above a value.
    /// ```rhai
    /// end_when: joint_above("door/hinge", deg(60))
    /// ```
    #[rhai_fn(return_raw)]
    pub fn joint_above(
        ctx: NativeCallContext,
        world_joint: ImmutableString,
        value: Dynamic,
    ) -> Res<Condition> {
        let (joint, value) = world_joint_value(&ctx, &world_joint, &value)?;
        Ok(CondDef::Plain(Check::WorldJointAbove { joint, value }))
    }
    /// A world joint is below a value.
    /// ```rhai
    /// end_when: joint_below("door/hinge", deg(5))
    /// ```
    #[rhai_fn(return_raw)]
    pub fn joint_below(
        ctx: NativeCallContext,
        world_joint: ImmutableString,
        value: Dynamic,
    ) -> Res<Condition> {
        let (joint, value) = world_joint_value(&ctx, &world_joint, &value)?;
        Ok(CondDef::Plain(Check::WorldJointBelow { joint, value }))
    }
    /// The gripper holds an object: its fingers closed on one (in pybullet both fingers touch it,
    /// or the door handle is grasped; the kinematic simulator holds an object of its world, such as
    /// the door handle, that is within tolerance of the EE as the fingers finish closing). Closing on
    /// nothing is not a grasp.
    /// ```rhai
    /// end_when: grasped()
    /// ```
    #[rhai_fn(return_raw)]
    pub fn grasped(ctx: NativeCallContext) -> Res<Condition> {
        super::needs_gripper(&ctx, "grasped()")?;
        Ok(CondDef::Plain(Check::Grasped))
    }
    /// The gripper has let go: it holds nothing and its fingers have finished opening (so it is not
    /// true the moment an open command is sent).
    /// ```rhai
    /// end_when: released()
    /// ```
    #[rhai_fn(return_raw)]
    pub fn released(ctx: NativeCallContext) -> Res<Condition> {
        super::needs_gripper(&ctx, "released()")?;
        Ok(CondDef::Plain(Check::Released))
    }
    /// The gripper's fingers have finished opening.
    /// ```rhai
    /// end_when: gripper_open()
    /// ```
    #[rhai_fn(return_raw)]
    pub fn gripper_open(ctx: NativeCallContext) -> Res<Condition> {
        super::needs_gripper(&ctx, "gripper_open()")?;
        Ok(CondDef::Plain(Check::Gripper(
            wbmpc_core::GripperState::Open,
        )))
    }
    /// The gripper's fingers have finished closing: fully closed, or stopped on what they hold.
    /// ```rhai
    /// end_when: gripper_closed()
    /// ```
    #[rhai_fn(return_raw)]
    pub fn gripper_closed(ctx: NativeCallContext) -> Res<Condition> {
        super::needs_gripper(&ctx, "gripper_closed()")?;
        Ok(CondDef::Plain(Check::Gripper(
            wbmpc_core::GripperState::Closed,
        )))
    }
    /// Two bodies touch.
    /// ```rhai
    /// end_when: contact("base_link", "door/leaf")
    /// ```
    #[rhai_fn(return_raw)]
    pub fn contact(
        ctx: NativeCallContext,
        body_a: ImmutableString,
        body_b: ImmutableString,
    ) -> Res<Condition> {
        super::contact_body(&ctx, &body_a)?;
        super::contact_body(&ctx, &body_b)?;
        Ok(CondDef::Plain(Check::Contact(
            body_a.to_string(),
            body_b.to_string(),
        )))
    }
    /// At least this long into the stage, s.
    /// ```rhai
    /// end_when: all([elapsed(1), ee_error_below(0.01)])
    /// ```
    #[rhai_fn(return_raw)]
    pub fn elapsed(seconds: Dynamic) -> Res<Condition> {
        Ok(CondDef::Plain(Check::Elapsed(non_negative(
            &seconds,
            "elapsed seconds",
        )?)))
    }
    /// Every condition holds.
    /// ```rhai
    /// end_when: all([grasped(), elapsed(5)])
    /// ```
    #[rhai_fn(return_raw)]
    pub fn all(conditions: Array) -> Res<Condition> {
        Ok(CondDef::All(cond_list(conditions, "all")?))
    }
    /// At least one condition holds.
    /// ```rhai
    /// end_when: any([grasped(), elapsed(5)])
    /// ```
    #[rhai_fn(return_raw)]
    pub fn any(conditions: Array) -> Res<Condition> {
        Ok(CondDef::Any(cond_list(conditions, "any")?))
    }
    /// The condition does not hold (also written `!condition`).
    /// ```rhai
    /// end_when: negate(grasped())
    /// ```
    /// ```rhai
    /// end_when: !grasped()
    /// ```
    #[rhai_fn(name = "negate", name = "!")]
    pub fn negate(condition: Condition) -> Condition {
        CondDef::Not(Box::new(condition))
    }
    /// For `start:`: the previous stage goes on until the condition holds (at most `timeout` s).
    /// ```rhai
    /// start: when(joint_above("door/hinge", 1.0), 10.0)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn when(condition: Dynamic, timeout: Dynamic) -> Res<StartWhen> {
        Ok(StartWhen {
            condition: cond_of(&condition, "when(condition, timeout)")?,
            timeout: positive(&timeout, "when timeout")?,
        })
    }
}

/// Gripper conditions need a robot with a gripper.
fn needs_gripper(ctx: &NativeCallContext, what: &str) -> Res<()> {
    let s = Session::of(ctx)?;
    if s.ctx.robot.gripper_joints.is_empty() {
        return Err(rt(format!(
            "{what}: robot '{}' has no gripper (its robot file has no [gripper] section)",
            s.ctx.robot.name
        )));
    }
    Ok(())
}

/// A body name `contact` can see: a robot link (`robot/<link>` when the other side is the robot
/// too), a world obstacle, or the floor; anything else is an error with the nearest names.
fn contact_body(ctx: &NativeCallContext, name: &str) -> Res<()> {
    let s = Session::of(ctx)?;
    let mut known: Vec<String> = s.ctx.robot.start_frames.keys().cloned().collect();
    known.extend(s.ctx.world.obstacle_names());
    known.push("floor".into());
    let bare = name.strip_prefix("robot/").unwrap_or(name);
    if known.iter().any(|k| k == name || k == bare) {
        return Ok(());
    }
    known.sort();
    let hint = hint_or_known(name, &known, 12);
    Err(rt(format!("contact: unknown body '{name}'{hint}")))
}

/// A script value that must be a condition.
pub(crate) fn cond_of(d: &Dynamic, what: &str) -> Res<CondDef> {
    d.clone().try_cast::<CondDef>().ok_or_else(|| {
        rt(format!(
            "{what} must be a Condition (e.g. ee_error_below(0.01)), got {}",
            type_of(d)
        ))
    })
}

fn cond_list(arr: Array, what: &str) -> Res<Vec<CondDef>> {
    if arr.is_empty() {
        return Err(rt(format!("{what}([]) needs at least one condition")));
    }
    arr.iter()
        .map(|d| cond_of(d, &format!("every element of {what}(...)")))
        .collect()
}

/// A known world joint's name and a finite value for it.
fn world_joint_value(ctx: &NativeCallContext, name: &str, value: &Dynamic) -> Res<(String, f64)> {
    let value = finite(value, "joint value")?;
    let s = Session::of(ctx)?;
    let joints = s.ctx.world.joint_names();
    if !joints.iter().any(|j| j == name) {
        let known = if joints.is_empty() {
            " (known: none)".to_string()
        } else {
            hint_or_known(name, &joints, usize::MAX)
        };
        return Err(rt(format!("unknown world joint '{name}'{known}")));
    }
    Ok((name.to_string(), value))
}
