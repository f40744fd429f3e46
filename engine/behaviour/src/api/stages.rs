//! Behaviours and stages: `behaviour(name)` and `b.stage(name, #{...})`, the stage map's keys
//! checked where they are written, and the gripper events a stage starts or ends with.
use crate::api::coerce::{non_negative, positive, rhai_pos, rt, rt_at, type_of, Res};
use crate::api::conditions::cond_of;
use crate::defs::*;
use crate::plan::{GripperCommand, OnTimeout};
use crate::session::Session;
use crate::suggest::{did_you_mean, hint_or_known};
use rhai::plugin::*;
use rhai::{Array, Dynamic, EvalAltResult, ImmutableString, Map, NativeCallContext};

/// Gripper events.
#[export_module]
pub(crate) mod events {
    use crate::api::coerce::Event;
    use crate::plan::GripperCommand;

    /// Open the gripper (for `on_start` / `on_end`); an error on a robot without a gripper.
    /// ```rhai
    /// on_start: open_gripper()
    /// ```
    #[rhai_fn(return_raw)]
    pub fn open_gripper(ctx: NativeCallContext) -> Res<Event> {
        gripper_event(&ctx, "open_gripper", GripperCommand::Open)
    }
    /// Close the gripper (for `on_start` / `on_end`); an error on a robot without a gripper.
    /// ```rhai
    /// on_end: close_gripper()
    /// ```
    #[rhai_fn(return_raw)]
    pub fn close_gripper(ctx: NativeCallContext) -> Res<Event> {
        gripper_event(&ctx, "close_gripper", GripperCommand::Close)
    }
}

/// A gripper event, refused for a robot whose file has no gripper.
fn gripper_event(
    ctx: &NativeCallContext,
    name: &str,
    command: GripperCommand,
) -> Res<crate::defs::EventDef> {
    let s = Session::of(ctx)?;
    if s.ctx.robot.gripper_joints.is_empty() {
        return Err(rt(format!(
            "{name}(): robot '{}' has no gripper (its robot file has no [gripper] section)",
            s.ctx.robot.name
        )));
    }
    Ok(crate::defs::EventDef(command))
}

/// Behaviours and stages.
#[export_module]
pub(crate) mod stages {
    use super::parse_stage;
    use crate::api::coerce::{non_negative, rt, Behaviour, Res};
    use crate::defs::{BehaviourDef, DEFAULT_MANIPULABILITY};
    use crate::session::Session;
    use rhai::{Dynamic, ImmutableString, Map, NativeCallContext};

    /// A new behaviour; the script must end with it.
    /// ```rhai
    /// let b = behaviour("reach");
    /// b.stage("go", #{ duration: 5, tasks: [ee_pose(target)] });
    /// b
    /// ```
    #[rhai_fn(return_raw)]
    pub fn behaviour(ctx: NativeCallContext, name: ImmutableString) -> Res<Behaviour> {
        if name.trim().is_empty() {
            return Err(rt("behaviour name must not be empty"));
        }
        Ok(BehaviourDef {
            name: name.to_string(),
            stages: vec![],
            manipulability: DEFAULT_MANIPULABILITY,
            origin: Session::of(&ctx)?.origin(&ctx),
        })
    }
    /// Append a stage. Keys: `start` (s, or `when(...)`), `duration`, `end_when` with `timeout`,
    /// `on_timeout` (`"next"` or `"abort"`), `abort_when` (a condition that, once it holds, ends the
    /// behaviour as failed: a grasp lost, a wipe fallen behind), `tasks`, `on_start`, `on_end`, `manipulability`,
    /// `allow_contact` (obstacle names the robot's base and gripper may touch: contact is the point; their
    /// collision constraints against these objects are left out, the arm's other links keep theirs),
    /// `reject_disturbances` (true: the MPC estimates and compensates forces that hold the
    /// arm's joints back; not where the arm pushes against a constraint on purpose).
    /// ```rhai
    /// b.stage("hold", #{ duration: 7.0, tasks: [ee_pose(hold()).weight(100)] });
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn stage(
        ctx: NativeCallContext,
        behaviour: &mut Behaviour,
        name: ImmutableString,
        stage: Map,
    ) -> Res<()> {
        if name.trim().is_empty() {
            return Err(rt("stage name must not be empty"));
        }
        if behaviour.stages.iter().any(|st| st.name == name.as_str()) {
            return Err(rt(format!(
                "stage '{name}' is declared twice in behaviour '{}'",
                behaviour.name
            )));
        }
        let session = Session::of(&ctx)?;
        let st = parse_stage(&session, &ctx, &name, &stage)?;
        behaviour.stages.push(st);
        Ok(())
    }
    /// The default weight of the manipulability term in every stage (default 0.01; 0 = off).
    /// ```rhai
    /// b.manipulability(0.0);
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn manipulability(behaviour: &mut Behaviour, w: Dynamic) -> Res<()> {
        behaviour.manipulability = non_negative(&w, "manipulability weight")?;
        Ok(())
    }
    /// The behaviour's name.
    /// ```rhai
    /// let n = b.name;
    /// ```
    #[rhai_fn(get = "name", pure)]
    pub fn name(behaviour: &mut Behaviour) -> String {
        behaviour.name.clone()
    }
    /// The behaviour's number of stages.
    /// ```rhai
    /// print(b.stage_count());
    /// ```
    #[rhai_fn(pure)]
    pub fn stage_count(behaviour: &mut Behaviour) -> i64 {
        behaviour.stages.len() as i64
    }
}

/// `on_start` / `on_end`: one event or an array of them.
fn events_of(d: &Dynamic, key: &str) -> Res<Vec<GripperCommand>> {
    if let Some(e) = d.clone().try_cast::<EventDef>() {
        return Ok(vec![e.0]);
    }
    if let Some(arr) = d.clone().try_cast::<Array>() {
        return arr
            .iter()
            .map(|e| {
                e.clone()
                    .try_cast::<EventDef>()
                    .map(|e| e.0)
                    .ok_or_else(|| {
                        rt(format!(
                            "{key} takes events such as close_gripper(), got {}",
                            type_of(e)
                        ))
                    })
            })
            .collect();
    }
    Err(rt(format!(
        "{key} takes an event such as close_gripper() or an array of them, got {}",
        type_of(d)
    )))
}

/// The keys a stage map may have.
pub(crate) const STAGE_KEYS: &[&str] = &[
    "start",
    "duration",
    "end_when",
    "abort_when",
    "timeout",
    "on_timeout",
    "tasks",
    "on_start",
    "on_end",
    "manipulability",
    "allow_contact",
    "reject_disturbances",
];

/// A stage map, its keys checked; an error points at the key it concerns when the map is written
/// in the `stage(...)` call.
fn parse_stage(session: &Session, ctx: &NativeCallContext, name: &str, map: &Map) -> Res<StageDef> {
    let origin = session.origin(ctx);
    let pos = ctx.call_position();
    let mut key_origins = Vec::new();
    for key in map.keys() {
        let at = session.find_key(&origin, key.as_str());
        key_origins.push((
            key.to_string(),
            at.clone().unwrap_or_else(|| origin.clone()),
        ));
        if !STAGE_KEYS.contains(&key.as_str()) {
            let msg = format!(
                "unknown key '{key}' in stage '{name}'{}",
                did_you_mean(key, STAGE_KEYS.iter().copied())
            );
            let p = at
                .filter(|o| o.file == origin.file)
                .and_then(|o| rhai_pos(&o))
                .unwrap_or(pos);
            return Err(rt_at(msg, p));
        }
    }
    let key_err = |key: &str, e: Box<EvalAltResult>| -> Box<EvalAltResult> {
        let msg = match *e {
            EvalAltResult::ErrorRuntime(m, _) => m.to_string(),
            other => other.to_string(),
        };
        let at = key_origins
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, o)| o.clone());
        let p = at
            .filter(|o| o.file == origin.file)
            .and_then(|o| rhai_pos(&o))
            .unwrap_or(pos);
        rt_at(format!("stage '{name}': {msg}"), p)
    };
    let get = |k: &str| map.get(k);
    let duration = get("duration")
        .map(|d| positive(d, "duration").map_err(|e| key_err("duration", e)))
        .transpose()?;
    let timeout = get("timeout")
        .map(|d| positive(d, "timeout").map_err(|e| key_err("timeout", e)))
        .transpose()?;
    let manipulability = get("manipulability")
        .map(|d| non_negative(d, "manipulability").map_err(|e| key_err("manipulability", e)))
        .transpose()?;
    let until = get("end_when")
        .map(|d| cond_of(d, "end_when").map_err(|e| key_err("end_when", e)))
        .transpose()?;
    let abort_when = get("abort_when")
        .map(|d| cond_of(d, "abort_when").map_err(|e| key_err("abort_when", e)))
        .transpose()?;
    let start = match get("start") {
        None => None,
        Some(d) if d.is::<StartWhen>() => Some(StartDef::When(d.clone().cast::<StartWhen>())),
        Some(d) if d.is::<CondDef>() => {
            return Err(key_err(
                "start",
                rt("a start condition needs a timeout: start: when(condition, timeout_s)"),
            ));
        }
        Some(d) => Some(StartDef::Time(
            non_negative(d, "start").map_err(|e| key_err("start", e))?,
        )),
    };
    let on_timeout = match get("on_timeout") {
        None => OnTimeout::Abort,
        Some(d) => match d.clone().try_cast::<ImmutableString>().as_deref() {
            Some("next") => OnTimeout::Next,
            Some("abort") => OnTimeout::Abort,
            _ => {
                return Err(key_err(
                    "on_timeout",
                    rt("on_timeout must be \"next\" or \"abort\""),
                ))
            }
        },
    };
    let tasks = match get("tasks") {
        None => {
            return Err(rt_at(
                format!("stage '{name}' has no tasks: add tasks: [ ... ]"),
                pos,
            ))
        }
        Some(d) => {
            let arr = d.clone().try_cast::<Array>().ok_or_else(|| {
                key_err(
                    "tasks",
                    rt(format!(
                        "tasks must be an array of tasks, got {}",
                        type_of(d)
                    )),
                )
            })?;
            if arr.is_empty() {
                return Err(key_err(
                    "tasks",
                    rt("tasks is empty: a stage needs at least one task"),
                ));
            }
            let mut tasks: Vec<TaskDef> = Vec::with_capacity(arr.len());
            for t in arr {
                let t = t.clone().try_cast::<TaskDef>().ok_or_else(|| {
                    key_err(
                        "tasks",
                        rt(format!(
                            "tasks must hold tasks such as ee_pose(...), got {}",
                            type_of(&t)
                        )),
                    )
                })?;
                if tasks.iter().any(|o| o.name == t.name) {
                    return Err(key_err(
                        "tasks",
                        rt(format!(
                            "task '{}' appears twice (name one with .named(\"...\"))",
                            t.name
                        )),
                    ));
                }
                tasks.push(t);
            }
            tasks
        }
    };
    let on_start = get("on_start")
        .map(|d| events_of(d, "on_start").map_err(|e| key_err("on_start", e)))
        .transpose()?
        .unwrap_or_default();
    let allow_contact = match get("allow_contact") {
        None => Vec::new(),
        Some(d) => {
            let arr = d.clone().try_cast::<Array>().ok_or_else(|| {
                key_err(
                    "allow_contact",
                    rt(format!(
                        "allow_contact must be an array of obstacle names, got {}",
                        type_of(d)
                    )),
                )
            })?;
            let known = session.ctx.world.obstacle_names();
            let mut names = Vec::with_capacity(arr.len());
            for v in arr {
                let n = v.clone().try_cast::<ImmutableString>().ok_or_else(|| {
                    key_err(
                        "allow_contact",
                        rt(format!(
                            "allow_contact must hold obstacle names, got {}",
                            type_of(&v)
                        )),
                    )
                })?;
                if !known.is_empty() && !known.iter().any(|k| k == n.as_str()) {
                    let hint = hint_or_known(&n, &known, usize::MAX);
                    return Err(key_err(
                        "allow_contact",
                        rt(format!("unknown obstacle '{n}'{hint}")),
                    ));
                }
                names.push(n.to_string());
            }
            names
        }
    };
    let on_end = get("on_end")
        .map(|d| events_of(d, "on_end").map_err(|e| key_err("on_end", e)))
        .transpose()?
        .unwrap_or_default();
    let reject_disturbances = match get("reject_disturbances") {
        None => false,
        Some(d) => d.as_bool().map_err(|_| {
            key_err(
                "reject_disturbances",
                rt(format!(
                    "reject_disturbances must be true or false, got {}",
                    type_of(d)
                )),
            )
        })?,
    };
    Ok(StageDef {
        name: name.to_string(),
        start,
        duration,
        until,
        abort_when,
        timeout,
        on_timeout,
        tasks,
        on_start,
        on_end,
        manipulability,
        allow_contact,
        reject_disturbances,
        origin,
        key_origins,
    })
}
