//! Tasks: the cost terms a stage weighs (EE pose and position, base position and heading, wheel
//! speeds, arm posture), each with its reference, weight schedule and Q.
use crate::api::coerce::{finite, rt, type_of, Res};
use crate::api::tracks::track_of;
use crate::defs::{PreviousRef, RefDef, TaskDef, TrackDef};
use crate::plan::{Reference, WeightSchedule};
use crate::session::Session;
use nalgebra::DVector;
use rhai::plugin::*;
use rhai::{Array, Dynamic, ImmutableString, NativeCallContext};
use wbmpc_core::ocp::TaskKind;

/// Tasks.
#[export_module]
pub(crate) mod tasks {
    use super::{ee_reference, posture_vector, reference_arg, task, world_only};
    use crate::api::coerce::{finite, non_negative, positive, rt, Res, Task};
    use crate::api::tracks::{convert_track, to_heading, to_point2, to_pose, to_position_pose};
    use crate::defs::{PreviousRef, RefDef};
    use crate::plan::Reference;
    use crate::session::Session;
    use nalgebra::DVector;
    use rhai::{Array, Dynamic, ImmutableString, NativeCallContext};
    use wbmpc_core::ocp::{OrientationError, TaskKind};

    /// The end-effector pose task: position and rotation-vector orientation error (Q = 10 I6).
    /// ```rhai
    /// ee_pose(line_to(target, 3.0)).weight(100)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn ee_pose(ctx: NativeCallContext, reference: Dynamic) -> Res<Task> {
        let kind = TaskKind::EePose {
            orientation: OrientationError::RotationVector,
        };
        let rf = reference_arg(&reference, "ee_pose", |t| {
            let track = convert_track(t, "ee_pose", to_pose, true)?;
            Ok(ee_reference(t, track))
        })?;
        task(&ctx, kind, "ee_pose", rf)
    }
    /// The end-effector position task (Q = 10 I3).
    /// ```rhai
    /// ee_position(vec3(1.3, 0.2, 0.7))
    /// ```
    #[rhai_fn(return_raw)]
    pub fn ee_position(ctx: NativeCallContext, reference: Dynamic) -> Res<Task> {
        let rf = reference_arg(&reference, "ee_position", |t| {
            let track = convert_track(t, "ee_position", to_position_pose, true)?;
            Ok(ee_reference(t, track))
        })?;
        task(&ctx, TaskKind::EePosition, "ee_position", rf)
    }
    /// The base (x, y) task (Q = 10 I2): a Track, Vec2, Vec3 or Pose.
    /// ```rhai
    /// base_position(line_to(vec2(2, 0), 8.0)).weight(50)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn base_position(ctx: NativeCallContext, reference: Dynamic) -> Res<Task> {
        let rf = reference_arg(&reference, "base_position", |t| {
            world_only(t, "base_position")?;
            let track = convert_track(t, "base_position", to_point2, true)?;
            Ok(Reference::Position2(track))
        })?;
        task(&ctx, TaskKind::BasePosition, "base_position", rf)
    }
    /// The base heading task, rad (Q = 10): a Track, an angle or a Pose.
    /// ```rhai
    /// base_heading(0.0)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn base_heading(ctx: NativeCallContext, reference: Dynamic) -> Res<Task> {
        let rf = reference_arg(&reference, "base_heading", |t| {
            world_only(t, "base_heading")?;
            let track = convert_track(t, "base_heading", to_heading, false)?;
            Ok(Reference::Heading(track))
        })?;
        task(&ctx, TaskKind::BaseHeading, "base_heading", rf)
    }
    /// The wheel speed task, one speed for all or one per base control; `wheel_velocity(0)` locks
    /// the base (Q = 10 I).
    /// ```rhai
    /// wheel_velocity(0.0).weight(100)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn wheel_velocity(ctx: NativeCallContext, speed: Dynamic) -> Res<Task> {
        let n = Session::of(&ctx)?.ctx.robot.n_base_u;
        let speeds = if let Some(arr) = speed.clone().try_cast::<Array>() {
            if arr.len() != n {
                return Err(rt(format!(
                    "wheel_velocity has {} entries; the base has {n} controls",
                    arr.len()
                )));
            }
            let vals: Res<Vec<f64>> = arr.iter().map(|x| finite(x, "wheel speed")).collect();
            DVector::from_vec(vals?)
        } else {
            DVector::from_element(n, finite(&speed, "wheel_velocity")?)
        };
        let rf = RefDef::Ref(Reference::Velocity(speeds));
        task(&ctx, TaskKind::WheelVelocity, "wheel_velocity", rf)
    }
    /// The arm joint posture task (Q = 10 I): `"ready"`, an array of joint angles, a track of joint
    /// arrays (`line_to([...], s)`, from the posture measured at the stage start) or `previous()`.
    /// ```rhai
    /// posture("ready").weight(0.1)
    /// ```
    /// ```rhai
    /// posture(line_to([0, -0.5, 0, -2.0, 0, 1.6, 0.8], 3.0)).weight(10)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn posture(ctx: NativeCallContext, posture: Dynamic) -> Res<Task> {
        let s = Session::of(&ctx)?;
        let rf = if posture.is::<PreviousRef>() {
            RefDef::Previous
        } else if let Some(t) = posture.clone().try_cast::<crate::defs::TrackDef>() {
            world_only(&t, "posture")?;
            let track = crate::api::tracks::convert_posture_track(&t, |q, what| {
                super::posture_angles(&s, q, what)
            })?;
            RefDef::Ref(Reference::Posture(track))
        } else {
            let q = posture_vector(&s, &posture)?;
            RefDef::Ref(Reference::Posture(crate::plan::PostureTrack::hold(Some(q))))
        };
        task(&ctx, TaskKind::Posture, "posture", rf)
    }
    /// Hold the arm posture measured at the stage start.
    /// ```rhai
    /// posture_hold().weight(1)
    /// ```
    #[rhai_fn(return_raw)]
    pub fn posture_hold(ctx: NativeCallContext) -> Res<Task> {
        let rf = RefDef::Ref(Reference::Posture(crate::plan::PostureTrack::hold(None)));
        task(&ctx, TaskKind::Posture, "posture", rf)
    }

    /// The task's weight in the stage (>= 0; 0 = off; default 1).
    /// ```rhai
    /// ee_pose(hold()).weight(100)
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn weight(task: &mut Task, w: Dynamic) -> Res<Task> {
        let w = non_negative(&w, &format!("weight of task '{}'", task.name))?;
        task.weight.value = w;
        if task.weight.ramp_s == 0.0 {
            task.weight.from = w;
        }
        Ok(task.clone())
    }
    /// Ramp the weight linearly from `from` to its weight over the stage's first `seconds`.
    /// ```rhai
    /// base_position(hold()).weight(50).ramp(0, 2.0)
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn ramp(task: &mut Task, from: Dynamic, seconds: Dynamic) -> Res<Task> {
        task.weight.from =
            non_negative(&from, &format!("ramp start weight of task '{}'", task.name))?;
        task.weight.ramp_s = positive(&seconds, "ramp duration")?;
        Ok(task.clone())
    }
    /// The task's Q diagonal: one number for all components, or one per component.
    /// ```rhai
    /// ee_pose(hold()).q([10, 10, 10, 1, 1, 1])
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn q(task: &mut Task, q: Dynamic) -> Res<Task> {
        let vals = if let Some(arr) = q.clone().try_cast::<Array>() {
            arr.iter()
                .map(|x| non_negative(x, &format!("Q entry of task '{}'", task.name)))
                .collect::<Res<Vec<f64>>>()?
        } else {
            vec![non_negative(&q, &format!("Q of task '{}'", task.name))?]
        };
        task.q = Some(vals);
        Ok(task.clone())
    }
    /// Give the task its own name (for two tasks of one kind).
    /// ```rhai
    /// ee_position(target).named("ee_coarse")
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn named(task: &mut Task, name: ImmutableString) -> Res<Task> {
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(rt(format!(
                "task name '{name}' must be letters, digits and '_'"
            )));
        }
        task.name = name.to_string();
        Ok(task.clone())
    }
    /// The EE orientation error: the paper's `"trace"` error (1 component) or the
    /// `"rotation_vector"` (3).
    /// ```rhai
    /// ee_pose(hold()).orientation("trace")
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn orientation(task: &mut Task, error: ImmutableString) -> Res<Task> {
        if !matches!(task.kind, TaskKind::EePose { .. }) {
            return Err(rt(format!(
                "orientation(...) applies to ee_pose tasks, not '{}'",
                task.name
            )));
        }
        let o = match error.as_str() {
            "trace" => OrientationError::Trace,
            "rotation_vector" => OrientationError::RotationVector,
            other => {
                return Err(rt(format!(
                    "orientation '{other}' is not \"trace\" or \"rotation_vector\""
                )))
            }
        };
        task.set_orientation(o);
        Ok(task.clone())
    }
    /// The task's name.
    /// ```rhai
    /// let n = t.name;
    /// ```
    #[rhai_fn(get = "name", pure)]
    pub fn name(task: &mut Task) -> String {
        task.name.clone()
    }
}

/// A task of `kind` with the default weight and Q, made where the script calls it.
fn task(ctx: &NativeCallContext, kind: TaskKind, name: &str, reference: RefDef) -> Res<TaskDef> {
    let s = Session::of(ctx)?;
    Ok(TaskDef {
        name: name.to_string(),
        kind,
        reference,
        weight: WeightSchedule::constant(1.0),
        q: None,
        origin: s.origin(ctx),
    })
}

/// A task's reference argument: `previous()`, a Track, or a value to hold.
fn reference_arg(
    d: &Dynamic,
    task: &str,
    make: impl Fn(&TrackDef) -> Res<Reference>,
) -> Res<RefDef> {
    if d.is::<PreviousRef>() {
        return Ok(RefDef::Previous);
    }
    let t = track_of(d).ok_or_else(|| {
        rt(format!(
            "{task} needs a Track or a value, got {}",
            type_of(d)
        ))
    })?;
    make(&t).map(RefDef::Ref)
}

/// An EE track as the plan's reference: in the world, or relative to the base (`.in_base()`).
fn ee_reference(t: &TrackDef, track: crate::plan::Track<nalgebra::Isometry3<f64>>) -> Reference {
    if t.in_base {
        Reference::PoseInBase(track)
    } else {
        Reference::Pose(track)
    }
}

/// `.in_base()` is for EE references.
fn world_only(t: &TrackDef, task: &str) -> Res<()> {
    if t.in_base {
        return Err(rt(format!(
            "{task}: .in_base() makes an EE reference move with the base; {task} references are in the world"
        )));
    }
    Ok(())
}

/// One angle per arm joint, each within its limits (`what` names the array in messages).
fn posture_angles(session: &Session, angles: &[f64], what: &str) -> Res<DVector<f64>> {
    let robot = &session.ctx.robot;
    if angles.len() != robot.n_arm() {
        return Err(rt(format!(
            "posture: {what} has {} joint angles; the arm has {} ({})",
            angles.len(),
            robot.n_arm(),
            robot.arm_joints.join(", ")
        )));
    }
    let q = DVector::from_column_slice(angles);
    for (i, joint) in robot.arm_joints.iter().enumerate() {
        if !q[i].is_finite() {
            return Err(rt(format!(
                "posture angle of {joint} is {}: it must be finite",
                q[i]
            )));
        }
        if let (Some(lo), Some(hi)) = (robot.joint_lower.get(i), robot.joint_upper.get(i)) {
            if q[i] < *lo || q[i] > *hi {
                return Err(rt(format!(
                    "posture angle of {joint} is {} rad, outside its limits [{lo}, {hi}]",
                    q[i]
                )));
            }
        }
    }
    Ok(q)
}

/// `"ready"` or one angle per arm joint, within the joint limits.
fn posture_vector(session: &Session, d: &Dynamic) -> Res<DVector<f64>> {
    let robot = &session.ctx.robot;
    if let Some(s) = d.clone().try_cast::<ImmutableString>() {
        return match s.as_str() {
            "ready" => Ok(robot.ready_pose.clone()),
            other => Err(rt(format!(
                "unknown posture '{other}' (known: \"ready\", or an array of {} joint angles)",
                robot.n_arm()
            ))),
        };
    }
    let arr = d.clone().try_cast::<Array>().ok_or_else(|| {
        rt(format!(
            "posture needs \"ready\" or an array of {} joint angles, got {}",
            robot.n_arm(),
            type_of(d)
        ))
    })?;
    if arr.len() != robot.n_arm() {
        return Err(rt(format!(
            "posture has {} joint angles; the arm has {} ({})",
            arr.len(),
            robot.n_arm(),
            robot.arm_joints.join(", ")
        )));
    }
    let mut q = DVector::zeros(arr.len());
    for (i, v) in arr.iter().enumerate() {
        let joint = &robot.arm_joints[i];
        q[i] = finite(v, &format!("posture angle of {joint}"))?;
        let (lo, hi) = (
            robot.joint_lower.get(i).copied(),
            robot.joint_upper.get(i).copied(),
        );
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if q[i] < lo || q[i] > hi {
                return Err(rt(format!(
                    "posture angle of {joint} is {} rad, outside its limits [{lo}, {hi}]",
                    q[i]
                )));
            }
        }
    }
    Ok(q)
}
