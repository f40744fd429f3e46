//! The script API: the types and functions registered into Rhai, each checked at the call so an
//! error points at the script line, and `API_DOCS`, the reference printed by `wbmpc doc`.
use crate::compile::Session;
use crate::defs::*;
use crate::error::Origin;
use crate::plan::{
    Condition, GripperCommand, OnTimeout, Reference, Segment, SegmentKind, Track, WeightSchedule,
};
use nalgebra::{DVector, Isometry3, Translation3, Unit, UnitQuaternion, Vector2, Vector3};
use rhai::{
    Array, Dynamic, Engine, EvalAltResult, ImmutableString, Map, NativeCallContext, Position,
};
use std::sync::Arc;
use wbmpc_core::ocp::{OrientationError, TaskKind};

pub(crate) type Res<T> = Result<T, Box<EvalAltResult>>;

/// A runtime error at the call (Rhai fills in the position).
pub(crate) fn rt(msg: impl Into<String>) -> Box<EvalAltResult> {
    EvalAltResult::ErrorRuntime(Dynamic::from(msg.into()), Position::NONE).into()
}

/// A Rhai position for an origin (Rhai counts in u16; a line past that falls back to the call).
fn rhai_pos(o: &Origin) -> Option<Position> {
    let line = u16::try_from(o.line).ok().filter(|l| *l > 0)?;
    let col = u16::try_from(o.col).ok()?;
    Some(Position::new(line, col))
}

fn rt_at(msg: impl Into<String>, pos: Position) -> Box<EvalAltResult> {
    EvalAltResult::ErrorRuntime(Dynamic::from(msg.into()), pos).into()
}

/// A friendly name of a script value's type.
pub(crate) fn type_of(d: &Dynamic) -> String {
    if d.is::<Isometry3<f64>>() {
        "Pose".into()
    } else if d.is::<Vector3<f64>>() {
        "Vec3".into()
    } else if d.is::<Vector2<f64>>() {
        "Vec2".into()
    } else if d.is::<UnitQuaternion<f64>>() {
        "Rot".into()
    } else if d.is::<TrackDef>() {
        "Track".into()
    } else if d.is::<TaskDef>() {
        "Task".into()
    } else if d.is::<CondDef>() {
        "Condition".into()
    } else if d.is::<EventDef>() {
        "Event".into()
    } else if d.is::<BehaviourDef>() {
        "Behaviour".into()
    } else if d.is_float() {
        "float".into()
    } else if d.is_int() {
        "int".into()
    } else if d.is_unit() {
        "() (nothing)".into()
    } else {
        d.type_name().rsplit("::").next().unwrap_or("?").to_string()
    }
}

/// A number from an int or a float (scripts may write `2` where `2.0` is meant).
pub(crate) fn num(d: &Dynamic, what: &str) -> Res<f64> {
    if let Ok(f) = d.as_float() {
        Ok(f)
    } else if let Ok(i) = d.as_int() {
        Ok(i as f64)
    } else {
        Err(rt(format!("{what} must be a number, got {}", type_of(d))))
    }
}

fn finite(d: &Dynamic, what: &str) -> Res<f64> {
    let v = num(d, what)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(rt(format!("{what} is {v}: it must be finite")))
    }
}

fn positive(d: &Dynamic, what: &str) -> Res<f64> {
    let v = finite(d, what)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(rt(format!("{what} is {v}: it must be > 0")))
    }
}

fn non_negative(d: &Dynamic, what: &str) -> Res<f64> {
    let v = num(d, what)?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(rt(format!("{what} is {v}: it must be finite and >= 0")))
    }
}

fn key_value(d: &Dynamic) -> Option<KeyValue> {
    if let Some(p) = d.clone().try_cast::<Isometry3<f64>>() {
        Some(KeyValue::Pose(p))
    } else if let Some(v) = d.clone().try_cast::<Vector3<f64>>() {
        Some(KeyValue::Vec3(v))
    } else if let Some(v) = d.clone().try_cast::<Vector2<f64>>() {
        Some(KeyValue::Vec2(v))
    } else {
        num(d, "").ok().map(KeyValue::Num)
    }
}

fn key_value_or_err(d: &Dynamic, what: &str) -> Res<KeyValue> {
    let v = key_value(d).ok_or_else(|| {
        rt(format!(
            "{what} must be a Pose, Vec3, Vec2 or number, got {}",
            type_of(d)
        ))
    })?;
    let ok = match &v {
        KeyValue::Pose(p) => p
            .translation
            .vector
            .iter()
            .chain(p.rotation.coords.iter())
            .all(|x| x.is_finite()),
        KeyValue::Vec3(p) => p.iter().all(|x| x.is_finite()),
        KeyValue::Vec2(p) => p.iter().all(|x| x.is_finite()),
        KeyValue::Num(x) => x.is_finite(),
    };
    if ok {
        Ok(v)
    } else {
        Err(rt(format!("{what} has a NaN or infinite component")))
    }
}

fn vec3_of(d: &Dynamic, what: &str) -> Res<Vector3<f64>> {
    match key_value(d) {
        Some(KeyValue::Vec3(v)) if v.iter().all(|x| x.is_finite()) => Ok(v),
        Some(KeyValue::Vec3(_)) => Err(rt(format!("{what} has a NaN or infinite component"))),
        _ => Err(rt(format!("{what} must be a Vec3, got {}", type_of(d)))),
    }
}

fn point2_of(d: &Dynamic, what: &str) -> Res<Vector2<f64>> {
    match key_value_or_err(d, what)? {
        KeyValue::Vec2(v) => Ok(v),
        KeyValue::Vec3(v) => Ok(v.xy()),
        KeyValue::Pose(p) => Ok(p.translation.vector.xy()),
        KeyValue::Num(_) => Err(rt(format!(
            "{what} must be a Vec2, Vec3 or Pose, got a number"
        ))),
    }
}

pub(crate) fn origin(session: &Session, ctx: &NativeCallContext) -> Origin {
    let pos = ctx.call_position();
    let file = ctx
        .call_source()
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| session.main_file.clone());
    Origin::new(file, pos.line().unwrap_or(0), pos.position().unwrap_or(0))
}

/// Levenshtein distance, for "did you mean" suggestions.
pub(crate) fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + usize::from(ca != *cb))
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

pub(crate) fn suggest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    let best = candidates
        .into_iter()
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 3))
        .min_by_key(|(d, _)| *d);
    match best {
        Some((_, c)) => format!(" (did you mean '{c}'?)"),
        None => String::new(),
    }
}

fn track_of(d: &Dynamic) -> Option<TrackDef> {
    if let Some(t) = d.clone().try_cast::<TrackDef>() {
        return Some(t);
    }
    key_value(d).map(|v| TrackDef {
        start: Some(v),
        segments: vec![],
    })
}

fn convert_track<V: Copy>(
    t: &TrackDef,
    task: &str,
    conv: impl Fn(&KeyValue) -> Result<V, String>,
    line_by_ok: bool,
) -> Res<Track<V>> {
    let start = t
        .start
        .as_ref()
        .map(&conv)
        .transpose()
        .map_err(|e| rt(format!("{task}: start value {e}")))?;
    let mut segments = Vec::with_capacity(t.segments.len());
    for (i, (duration, seg)) in t.segments.iter().enumerate() {
        let kind = match seg {
            SegDef::LineTo(v) => SegmentKind::LineTo(
                conv(v).map_err(|e| rt(format!("{task}: keypoint {} {e}", i + 1)))?,
            ),
            SegDef::LineBy(d) if line_by_ok => SegmentKind::LineBy(*d),
            SegDef::LineBy(_) => {
                return Err(rt(format!(
                    "{task}: line_by moves a position; it cannot be used for {task}"
                )))
            }
            SegDef::Arc { point, axis, angle } => SegmentKind::Arc {
                point: *point,
                axis: *axis,
                angle: *angle,
            },
            SegDef::Wait => SegmentKind::Wait,
        };
        segments.push(Segment {
            duration: *duration,
            kind,
        });
    }
    Ok(Track { start, segments })
}

fn to_pose(v: &KeyValue) -> Result<Isometry3<f64>, String> {
    match v {
        KeyValue::Pose(p) => Ok(*p),
        other => Err(format!(
            "must be a Pose (use pose(position, rotation)), got a {}",
            other.type_name()
        )),
    }
}

fn to_position_pose(v: &KeyValue) -> Result<Isometry3<f64>, String> {
    match v {
        KeyValue::Pose(p) => Ok(*p),
        KeyValue::Vec3(p) => Ok(Isometry3::translation(p.x, p.y, p.z)),
        other => Err(format!(
            "must be a Vec3 or Pose, got a {}",
            other.type_name()
        )),
    }
}

fn to_point2(v: &KeyValue) -> Result<Vector2<f64>, String> {
    match v {
        KeyValue::Vec2(p) => Ok(*p),
        KeyValue::Vec3(p) => Ok(p.xy()),
        KeyValue::Pose(p) => Ok(p.translation.vector.xy()),
        KeyValue::Num(_) => Err("must be a Vec2, Vec3 or Pose, got a number".into()),
    }
}

fn to_heading(v: &KeyValue) -> Result<f64, String> {
    match v {
        KeyValue::Num(x) => Ok(*x),
        KeyValue::Pose(p) => Ok(p.rotation.euler_angles().2),
        other => Err(format!(
            "must be an angle (rad) or a Pose, got a {}",
            other.type_name()
        )),
    }
}

fn task(
    session: &Session,
    ctx: &NativeCallContext,
    kind: TaskKind,
    name: &str,
    reference: RefDef,
) -> TaskDef {
    TaskDef {
        name: name.to_string(),
        kind,
        reference,
        weight: WeightSchedule::constant(1.0),
        q: None,
        origin: origin(session, ctx),
    }
}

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

fn cond_of(d: &Dynamic, what: &str) -> Res<CondDef> {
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
    "timeout",
    "on_timeout",
    "tasks",
    "on_start",
    "on_end",
    "manipulability",
    "allow_contact",
    "reject_disturbances",
];

fn parse_stage(session: &Session, ctx: &NativeCallContext, name: &str, map: &Map) -> Res<StageDef> {
    let origin = origin(session, ctx);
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
                suggest(key, STAGE_KEYS.iter().copied())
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
                    let hint = suggest(&n, known.iter().map(|s| s.as_str()));
                    let hint = if hint.is_empty() {
                        format!(" (known: {})", known.join(", "))
                    } else {
                        hint
                    };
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

/// Register every type and function of the behaviour API.
pub(crate) fn register(engine: &mut Engine, session: Arc<Session>) {
    engine
        .register_type_with_name::<Vector3<f64>>("Vec3")
        .register_type_with_name::<Vector2<f64>>("Vec2")
        .register_type_with_name::<UnitQuaternion<f64>>("Rot")
        .register_type_with_name::<Isometry3<f64>>("Pose")
        .register_type_with_name::<TrackDef>("Track")
        .register_type_with_name::<TaskDef>("Task")
        .register_type_with_name::<CondDef>("Condition")
        .register_type_with_name::<StartWhen>("StartWhen")
        .register_type_with_name::<EventDef>("Event")
        .register_type_with_name::<PreviousRef>("Previous")
        .register_type_with_name::<BehaviourDef>("Behaviour");

    // ---- numbers and vectors
    engine.register_fn("deg", |d: Dynamic| -> Res<f64> {
        Ok(finite(&d, "deg(x)")?.to_radians())
    });
    engine.register_fn(
        "vec3",
        |x: Dynamic, y: Dynamic, z: Dynamic| -> Res<Vector3<f64>> {
            Ok(Vector3::new(
                finite(&x, "vec3 x")?,
                finite(&y, "vec3 y")?,
                finite(&z, "vec3 z")?,
            ))
        },
    );
    engine.register_fn("vec2", |x: Dynamic, y: Dynamic| -> Res<Vector2<f64>> {
        Ok(Vector2::new(finite(&x, "vec2 x")?, finite(&y, "vec2 y")?))
    });
    engine
        .register_get("x", |v: &mut Vector3<f64>| v.x)
        .register_get("y", |v: &mut Vector3<f64>| v.y)
        .register_get("z", |v: &mut Vector3<f64>| v.z);
    engine
        .register_get("x", |v: &mut Vector2<f64>| v.x)
        .register_get("y", |v: &mut Vector2<f64>| v.y);
    engine
        .register_fn("+", |a: Vector3<f64>, b: Vector3<f64>| a + b)
        .register_fn("-", |a: Vector3<f64>, b: Vector3<f64>| a - b)
        .register_fn("-", |a: Vector3<f64>| -a)
        .register_fn("*", |a: Vector3<f64>, s: f64| a * s)
        .register_fn("*", |a: Vector3<f64>, s: i64| a * s as f64)
        .register_fn("*", |s: f64, a: Vector3<f64>| a * s)
        .register_fn("*", |s: i64, a: Vector3<f64>| a * s as f64)
        .register_fn("+", |a: Vector2<f64>, b: Vector2<f64>| a + b)
        .register_fn("-", |a: Vector2<f64>, b: Vector2<f64>| a - b)
        .register_fn("*", |a: Vector2<f64>, s: f64| a * s)
        .register_fn("*", |s: f64, a: Vector2<f64>| a * s)
        .register_fn("*", |a: Vector2<f64>, s: i64| a * s as f64)
        .register_fn("*", |s: i64, a: Vector2<f64>| a * s as f64)
        .register_fn("-", |a: Vector2<f64>| -a)
        .register_fn("norm", |a: &mut Vector3<f64>| a.norm())
        .register_fn("norm", |a: &mut Vector2<f64>| a.norm())
        .register_fn("dot", |a: Vector3<f64>, b: Vector3<f64>| a.dot(&b))
        .register_fn("cross", |a: Vector3<f64>, b: Vector3<f64>| a.cross(&b))
        .register_fn("normalized", |a: Vector3<f64>| -> Res<Vector3<f64>> {
            a.try_normalize(1e-12)
                .ok_or_else(|| rt("cannot normalise a zero vector"))
        })
        .register_fn("to_string", |a: &mut Vector3<f64>| {
            format!("vec3({}, {}, {})", a.x, a.y, a.z)
        })
        .register_fn("to_string", |a: &mut Vector2<f64>| {
            format!("vec2({}, {})", a.x, a.y)
        })
        .register_fn("to_debug", |a: &mut Vector3<f64>| {
            format!("vec3({}, {}, {})", a.x, a.y, a.z)
        })
        .register_fn("to_debug", |a: &mut Vector2<f64>| {
            format!("vec2({}, {})", a.x, a.y)
        });

    // ---- rotations and poses
    engine
        .register_fn(
            "rot_rpy",
            |r: Dynamic, p: Dynamic, y: Dynamic| -> Res<UnitQuaternion<f64>> {
                Ok(UnitQuaternion::from_euler_angles(
                    finite(&r, "roll")?,
                    finite(&p, "pitch")?,
                    finite(&y, "yaw")?,
                ))
            },
        )
        .register_fn(
            "rot_axis_angle",
            |axis: Dynamic, angle: Dynamic| -> Res<UnitQuaternion<f64>> {
                let axis = Unit::try_new(vec3_of(&axis, "axis")?, 1e-12)
                    .ok_or_else(|| rt("axis must not be zero"))?;
                Ok(UnitQuaternion::from_axis_angle(
                    &axis,
                    finite(&angle, "angle")?,
                ))
            },
        )
        .register_fn("rot_identity", UnitQuaternion::<f64>::identity)
        .register_fn("*", |a: UnitQuaternion<f64>, b: UnitQuaternion<f64>| a * b)
        .register_fn("*", |a: UnitQuaternion<f64>, v: Vector3<f64>| a * v)
        .register_fn("inverse", |a: UnitQuaternion<f64>| a.inverse())
        .register_fn("angle", |a: &mut UnitQuaternion<f64>| a.angle())
        .register_get("yaw", |a: &mut UnitQuaternion<f64>| a.euler_angles().2)
        .register_fn("to_string", |a: &mut UnitQuaternion<f64>| {
            let (r, p, y) = a.euler_angles();
            format!("rot_rpy({r}, {p}, {y})")
        })
        .register_fn("to_debug", |a: &mut UnitQuaternion<f64>| {
            let (r, p, y) = a.euler_angles();
            format!("rot_rpy({r}, {p}, {y})")
        });
    engine
        .register_fn("pose", |p: Dynamic| -> Res<Isometry3<f64>> {
            let p = vec3_of(&p, "pose position")?;
            Ok(Isometry3::translation(p.x, p.y, p.z))
        })
        .register_fn(
            "pose",
            |p: Dynamic, r: UnitQuaternion<f64>| -> Res<Isometry3<f64>> {
                let p = vec3_of(&p, "pose position")?;
                Ok(Isometry3::from_parts(Translation3::from(p), r))
            },
        )
        .register_get("position", |p: &mut Isometry3<f64>| p.translation.vector)
        .register_get("rotation", |p: &mut Isometry3<f64>| p.rotation)
        .register_get("x_axis", |p: &mut Isometry3<f64>| p.rotation * Vector3::x())
        .register_get("y_axis", |p: &mut Isometry3<f64>| p.rotation * Vector3::y())
        .register_get("z_axis", |p: &mut Isometry3<f64>| p.rotation * Vector3::z())
        .register_fn("*", |a: Isometry3<f64>, b: Isometry3<f64>| a * b)
        .register_fn("*", |a: Isometry3<f64>, v: Vector3<f64>| {
            a.transform_point(&v.into()).coords
        })
        .register_fn("inverse", |a: Isometry3<f64>| a.inverse())
        .register_fn(
            "moved",
            |a: Isometry3<f64>, d: Dynamic| -> Res<Isometry3<f64>> {
                let d = vec3_of(&d, "moved(displacement)")?;
                Ok(Isometry3::from_parts(
                    Translation3::from(a.translation.vector + d),
                    a.rotation,
                ))
            },
        )
        .register_fn(
            "offset",
            |a: Isometry3<f64>, x: Dynamic, y: Dynamic, z: Dynamic| -> Res<Isometry3<f64>> {
                let d = Vector3::new(
                    finite(&x, "offset x")?,
                    finite(&y, "offset y")?,
                    finite(&z, "offset z")?,
                );
                Ok(a * Isometry3::translation(d.x, d.y, d.z))
            },
        )
        .register_fn("rotated", |a: Isometry3<f64>, r: UnitQuaternion<f64>| {
            Isometry3::from_parts(a.translation, a.rotation * r)
        })
        .register_fn(
            "approach",
            |target: Isometry3<f64>, distance: Dynamic| -> Res<Isometry3<f64>> {
                let d = finite(&distance, "approach distance")?;
                let back = target.rotation * Vector3::z() * d;
                Ok(Isometry3::from_parts(
                    Translation3::from(target.translation.vector - back),
                    target.rotation,
                ))
            },
        )
        .register_fn("to_string", |a: &mut Isometry3<f64>| {
            let t = a.translation.vector;
            let (r, p, y) = a.rotation.euler_angles();
            format!(
                "pose(vec3({}, {}, {}), rot_rpy({r}, {p}, {y}))",
                t.x, t.y, t.z
            )
        })
        .register_fn("to_debug", |a: &mut Isometry3<f64>| {
            let t = a.translation.vector;
            let (r, p, y) = a.rotation.euler_angles();
            format!(
                "pose(vec3({}, {}, {}), rot_rpy({r}, {p}, {y}))",
                t.x, t.y, t.z
            )
        });

    // ---- frames and robot facts
    let s = session.clone();
    engine.register_fn(
        "frame",
        move |name: ImmutableString| -> Res<Isometry3<f64>> {
            let world = &s.ctx.world;
            if let Some(f) = world.frame(name.as_str(), &s.world_joints) {
                return Ok(f);
            }
            if let Some(f) = s.ctx.robot.start_frames.get(name.as_str()) {
                return Ok(*f);
            }
            let mut names = world.frame_names();
            names.extend(s.ctx.robot.start_frames.keys().cloned());
            let hint = suggest(&name, names.iter().map(|s| s.as_str()));
            let known = if hint.is_empty() && !names.is_empty() && names.len() <= 12 {
                format!(" (known: {})", names.join(", "))
            } else {
                hint
            };
            Err(rt(format!("unknown frame '{name}'{known}")))
        },
    );
    // the robot's own frames at its start, by role (no link names in portable scripts)
    let s = session.clone();
    engine.register_fn("ee", move || -> Isometry3<f64> {
        s.ctx.robot.world_from_ee_start
    });
    let s = session.clone();
    engine.register_fn("base", move || -> Isometry3<f64> {
        s.ctx.robot.world_from_base_start
    });
    // a behaviour written for one robot (or base kind) says so, and why; elsewhere it does not compile
    let s = session.clone();
    engine.register_fn(
        "requires_robot",
        move |names: Array, why: ImmutableString| -> Res<()> {
            let robot = &s.ctx.robot.name;
            let names: Vec<String> = names.iter().map(|n| n.to_string()).collect();
            if names.iter().any(|n| n == robot) {
                return Ok(());
            }
            Err(rt(format!(
                "this behaviour is written for robot {} ({why}); this run's robot is '{robot}'",
                names.join(" or ")
            )))
        },
    );
    let s = session.clone();
    engine.register_fn(
        "requires_base",
        move |kind: ImmutableString, why: ImmutableString| -> Res<()> {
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
        },
    );
    let s = session.clone();
    engine.register_fn("ready_pose", move || -> Array {
        s.ctx
            .robot
            .ready_pose
            .iter()
            .map(|v| Dynamic::from_float(*v))
            .collect()
    });

    // ---- tracks
    engine.register_fn("hold", || TrackDef {
        start: None,
        segments: vec![],
    });
    engine.register_fn("hold", |v: Dynamic| -> Res<TrackDef> {
        Ok(TrackDef {
            start: Some(key_value_or_err(&v, "hold(value)")?),
            segments: vec![],
        })
    });
    engine.register_fn("previous", || PreviousRef);
    fn push(t: &mut TrackDef, duration: &Dynamic, seg: SegDef) -> Res<TrackDef> {
        let d = positive(duration, "segment duration")?;
        t.segments.push((d, seg));
        Ok(t.clone())
    }
    fn arc(frame: &Dynamic, angle: &Dynamic) -> Res<SegDef> {
        let f = frame.clone().try_cast::<Isometry3<f64>>().ok_or_else(|| {
            rt(format!(
                "arc_about needs the hinge frame (a Pose), got {}",
                type_of(frame)
            ))
        })?;
        let axis = Unit::new_normalize(f.rotation * Vector3::z());
        Ok(SegDef::Arc {
            point: f.translation.vector,
            axis,
            angle: finite(angle, "arc angle")?,
        })
    }
    engine
        .register_fn(
            "line_to",
            |t: &mut TrackDef, v: Dynamic, d: Dynamic| -> Res<TrackDef> {
                let v = key_value_or_err(&v, "line_to target")?;
                push(t, &d, SegDef::LineTo(v))
            },
        )
        .register_fn(
            "line_by",
            |t: &mut TrackDef, v: Dynamic, d: Dynamic| -> Res<TrackDef> {
                let v = vec3_of(&v, "line_by displacement")?;
                push(t, &d, SegDef::LineBy(v))
            },
        )
        .register_fn(
            "arc_about",
            |t: &mut TrackDef, f: Dynamic, a: Dynamic, d: Dynamic| -> Res<TrackDef> {
                let seg = arc(&f, &a)?;
                push(t, &d, seg)
            },
        )
        .register_fn(
            "arc_about",
            |t: &mut TrackDef,
             p: Dynamic,
             axis: Dynamic,
             a: Dynamic,
             d: Dynamic|
             -> Res<TrackDef> {
                let point = vec3_of(&p, "arc point")?;
                let axis = Unit::try_new(vec3_of(&axis, "arc axis")?, 1e-12)
                    .ok_or_else(|| rt("arc axis must not be zero"))?;
                push(
                    t,
                    &d,
                    SegDef::Arc {
                        point,
                        axis,
                        angle: finite(&a, "arc angle")?,
                    },
                )
            },
        )
        .register_fn("wait", |t: &mut TrackDef, d: Dynamic| -> Res<TrackDef> {
            push(t, &d, SegDef::Wait)
        })
        .register_fn("line_to", |v: Dynamic, d: Dynamic| -> Res<TrackDef> {
            let v = key_value_or_err(&v, "line_to target")?;
            push(
                &mut TrackDef {
                    start: None,
                    segments: vec![],
                },
                &d,
                SegDef::LineTo(v),
            )
        })
        .register_fn("line_by", |v: Dynamic, d: Dynamic| -> Res<TrackDef> {
            let v = vec3_of(&v, "line_by displacement")?;
            push(
                &mut TrackDef {
                    start: None,
                    segments: vec![],
                },
                &d,
                SegDef::LineBy(v),
            )
        })
        .register_fn(
            "arc_about",
            |f: Dynamic, a: Dynamic, d: Dynamic| -> Res<TrackDef> {
                let seg = arc(&f, &a)?;
                push(
                    &mut TrackDef {
                        start: None,
                        segments: vec![],
                    },
                    &d,
                    seg,
                )
            },
        )
        .register_get("duration", |t: &mut TrackDef| {
            t.segments.iter().map(|(d, _)| d).sum::<f64>()
        });

    // ---- tasks
    let s = session.clone();
    engine.register_fn(
        "ee_pose",
        move |ctx: NativeCallContext, r: Dynamic| -> Res<TaskDef> {
            let kind = TaskKind::EePose {
                orientation: OrientationError::RotationVector,
            };
            let rf = reference_arg(&r, "ee_pose", |t| {
                Ok(Reference::Pose(convert_track(t, "ee_pose", to_pose, true)?))
            })?;
            Ok(task(&s, &ctx, kind, "ee_pose", rf))
        },
    );
    let s = session.clone();
    engine.register_fn(
        "ee_position",
        move |ctx: NativeCallContext, r: Dynamic| -> Res<TaskDef> {
            let rf = reference_arg(&r, "ee_position", |t| {
                Ok(Reference::Pose(convert_track(
                    t,
                    "ee_position",
                    to_position_pose,
                    true,
                )?))
            })?;
            Ok(task(&s, &ctx, TaskKind::EePosition, "ee_position", rf))
        },
    );
    let s = session.clone();
    engine.register_fn(
        "base_position",
        move |ctx: NativeCallContext, r: Dynamic| -> Res<TaskDef> {
            let rf = reference_arg(&r, "base_position", |t| {
                Ok(Reference::Position2(convert_track(
                    t,
                    "base_position",
                    to_point2,
                    true,
                )?))
            })?;
            Ok(task(&s, &ctx, TaskKind::BasePosition, "base_position", rf))
        },
    );
    let s = session.clone();
    engine.register_fn(
        "base_heading",
        move |ctx: NativeCallContext, r: Dynamic| -> Res<TaskDef> {
            let rf = reference_arg(&r, "base_heading", |t| {
                Ok(Reference::Heading(convert_track(
                    t,
                    "base_heading",
                    to_heading,
                    false,
                )?))
            })?;
            Ok(task(&s, &ctx, TaskKind::BaseHeading, "base_heading", rf))
        },
    );
    let s = session.clone();
    engine.register_fn(
        "wheel_velocity",
        move |ctx: NativeCallContext, v: Dynamic| -> Res<TaskDef> {
            let n = s.ctx.robot.n_base_u;
            let speeds = if let Some(arr) = v.clone().try_cast::<Array>() {
                if arr.len() != n {
                    return Err(rt(format!(
                        "wheel_velocity has {} entries; the base has {n} controls",
                        arr.len()
                    )));
                }
                let vals: Res<Vec<f64>> = arr.iter().map(|x| finite(x, "wheel speed")).collect();
                DVector::from_vec(vals?)
            } else {
                DVector::from_element(n, finite(&v, "wheel_velocity")?)
            };
            Ok(task(
                &s,
                &ctx,
                TaskKind::WheelVelocity,
                "wheel_velocity",
                RefDef::Ref(Reference::Velocity(speeds)),
            ))
        },
    );
    let s = session.clone();
    engine.register_fn(
        "posture",
        move |ctx: NativeCallContext, v: Dynamic| -> Res<TaskDef> {
            let rf = if v.is::<PreviousRef>() {
                RefDef::Previous
            } else {
                RefDef::Ref(Reference::Posture(Some(posture_vector(&s, &v)?)))
            };
            Ok(task(&s, &ctx, TaskKind::Posture, "posture", rf))
        },
    );
    let s = session.clone();
    engine.register_fn("posture_hold", move |ctx: NativeCallContext| -> TaskDef {
        task(
            &s,
            &ctx,
            TaskKind::Posture,
            "posture",
            RefDef::Ref(Reference::Posture(None)),
        )
    });
    engine
        .register_fn("weight", |t: &mut TaskDef, w: Dynamic| -> Res<TaskDef> {
            let w = non_negative(&w, &format!("weight of task '{}'", t.name))?;
            t.weight.value = w;
            if t.weight.ramp_s == 0.0 {
                t.weight.from = w;
            }
            Ok(t.clone())
        })
        .register_fn(
            "ramp",
            |t: &mut TaskDef, from: Dynamic, secs: Dynamic| -> Res<TaskDef> {
                t.weight.from =
                    non_negative(&from, &format!("ramp start weight of task '{}'", t.name))?;
                t.weight.ramp_s = positive(&secs, "ramp duration")?;
                Ok(t.clone())
            },
        )
        .register_fn("q", |t: &mut TaskDef, q: Dynamic| -> Res<TaskDef> {
            let vals = if let Some(arr) = q.clone().try_cast::<Array>() {
                arr.iter()
                    .map(|x| non_negative(x, &format!("Q entry of task '{}'", t.name)))
                    .collect::<Res<Vec<f64>>>()?
            } else {
                vec![non_negative(&q, &format!("Q of task '{}'", t.name))?]
            };
            t.q = Some(vals);
            Ok(t.clone())
        })
        .register_fn(
            "named",
            |t: &mut TaskDef, name: ImmutableString| -> Res<TaskDef> {
                if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                    return Err(rt(format!(
                        "task name '{name}' must be letters, digits and '_'"
                    )));
                }
                t.name = name.to_string();
                Ok(t.clone())
            },
        )
        .register_fn(
            "orientation",
            |t: &mut TaskDef, o: ImmutableString| -> Res<TaskDef> {
                if !matches!(t.kind, TaskKind::EePose { .. }) {
                    return Err(rt(format!(
                        "orientation(...) applies to ee_pose tasks, not '{}'",
                        t.name
                    )));
                }
                let o = match o.as_str() {
                    "trace" => OrientationError::Trace,
                    "rotation_vector" => OrientationError::RotationVector,
                    other => {
                        return Err(rt(format!(
                            "orientation '{other}' is not \"trace\" or \"rotation_vector\""
                        )))
                    }
                };
                t.set_orientation(o);
                Ok(t.clone())
            },
        )
        .register_get("name", |t: &mut TaskDef| t.name.clone());

    // ---- conditions
    engine
        .register_fn("ee_error_below", |m: Dynamic| -> Res<CondDef> {
            Ok(CondDef::EeError {
                position_m: positive(&m, "ee_error_below distance")?,
                rotation_rad: f64::INFINITY,
            })
        })
        .register_fn("ee_error_below", |m: Dynamic, r: Dynamic| -> Res<CondDef> {
            Ok(CondDef::EeError {
                position_m: positive(&m, "ee_error_below distance")?,
                rotation_rad: positive(&r, "ee_error_below angle")?,
            })
        })
        .register_fn("base_error_below", |m: Dynamic| -> Res<CondDef> {
            Ok(CondDef::BaseError {
                m: positive(&m, "base_error_below distance")?,
            })
        })
        .register_fn("base_near", |p: Dynamic, tol: Dynamic| -> Res<CondDef> {
            Ok(CondDef::Plain(Condition::BaseNear {
                point: point2_of(&p, "base_near point")?,
                tolerance_m: positive(&tol, "base_near tolerance")?,
            }))
        })
        .register_fn("base_beyond", |p: Dynamic, n: Dynamic| -> Res<CondDef> {
            let normal = point2_of(&n, "base_beyond direction")?;
            if normal.norm() < 1e-12 {
                return Err(rt("base_beyond direction must not be zero"));
            }
            Ok(CondDef::Plain(Condition::BaseBeyond {
                point: point2_of(&p, "base_beyond point")?,
                normal: normal.normalize(),
            }))
        })
        .register_fn("grasped", || CondDef::Plain(Condition::Grasped(true)))
        .register_fn("released", || CondDef::Plain(Condition::Grasped(false)))
        .register_fn("contact", |a: ImmutableString, b: ImmutableString| {
            CondDef::Plain(Condition::Contact(a.to_string(), b.to_string()))
        })
        .register_fn("elapsed", |s: Dynamic| -> Res<CondDef> {
            Ok(CondDef::Plain(Condition::Elapsed(non_negative(
                &s,
                "elapsed seconds",
            )?)))
        })
        .register_fn("all", |a: Array| -> Res<CondDef> {
            Ok(CondDef::All(cond_list(a, "all")?))
        })
        .register_fn("any", |a: Array| -> Res<CondDef> {
            Ok(CondDef::Any(cond_list(a, "any")?))
        })
        .register_fn("negate", |c: CondDef| CondDef::Not(Box::new(c)))
        .register_fn("!", |c: CondDef| CondDef::Not(Box::new(c)))
        .register_fn("when", |c: Dynamic, t: Dynamic| -> Res<StartWhen> {
            Ok(StartWhen {
                condition: cond_of(&c, "when(condition, timeout)")?,
                timeout: positive(&t, "when timeout")?,
            })
        });
    for (fname, above) in [("joint_above", true), ("joint_below", false)] {
        let s = session.clone();
        engine.register_fn(
            fname,
            move |name: ImmutableString, v: Dynamic| -> Res<CondDef> {
                let value = finite(&v, "joint value")?;
                let joints = s.ctx.world.joint_names();
                if !joints.iter().any(|j| j == name.as_str()) {
                    let hint = suggest(&name, joints.iter().map(|s| s.as_str()));
                    let known = if hint.is_empty() {
                        format!(
                            " (known: {})",
                            if joints.is_empty() {
                                "none".to_string()
                            } else {
                                joints.join(", ")
                            }
                        )
                    } else {
                        hint
                    };
                    return Err(rt(format!("unknown world joint '{name}'{known}")));
                }
                let joint = name.to_string();
                Ok(CondDef::Plain(if above {
                    Condition::WorldJointAbove { joint, value }
                } else {
                    Condition::WorldJointBelow { joint, value }
                }))
            },
        );
    }

    // ---- events
    for (name, command) in [
        ("open_gripper", GripperCommand::Open),
        ("close_gripper", GripperCommand::Close),
    ] {
        let s = session.clone();
        engine.register_fn(name, move || -> Res<EventDef> {
            if s.ctx.robot.gripper_joints.is_empty() {
                return Err(rt(format!(
                    "{name}(): robot '{}' has no gripper (its robot file has no [gripper] section)",
                    s.ctx.robot.name
                )));
            }
            Ok(EventDef(command))
        });
    }

    // ---- behaviours and stages
    let s = session.clone();
    engine.register_fn(
        "behaviour",
        move |ctx: NativeCallContext, name: ImmutableString| -> Res<BehaviourDef> {
            if name.trim().is_empty() {
                return Err(rt("behaviour name must not be empty"));
            }
            Ok(BehaviourDef {
                name: name.to_string(),
                stages: vec![],
                manipulability: DEFAULT_MANIPULABILITY,
                origin: origin(&s, &ctx),
            })
        },
    );
    let s = session.clone();
    engine.register_fn(
        "stage",
        move |ctx: NativeCallContext,
              b: &mut BehaviourDef,
              name: ImmutableString,
              map: Map|
              -> Res<()> {
            if name.trim().is_empty() {
                return Err(rt("stage name must not be empty"));
            }
            if b.stages.iter().any(|st| st.name == name.as_str()) {
                return Err(rt(format!(
                    "stage '{name}' is declared twice in behaviour '{}'",
                    b.name
                )));
            }
            let st = parse_stage(&s, &ctx, &name, &map)?;
            b.stages.push(st);
            Ok(())
        },
    );
    engine.register_fn(
        "manipulability",
        |b: &mut BehaviourDef, w: Dynamic| -> Res<()> {
            b.manipulability = non_negative(&w, "manipulability weight")?;
            Ok(())
        },
    );
    engine.register_get("name", |b: &mut BehaviourDef| b.name.clone());
    engine.register_fn("stage_count", |b: &mut BehaviourDef| b.stages.len() as i64);
}

/// One entry of the script API reference.
pub struct ApiDoc {
    pub signature: &'static str,
    pub doc: &'static str,
    pub example: &'static str,
}

macro_rules! api {
    ($($sig:literal => $doc:literal, $ex:literal;)*) => { &[$(ApiDoc { signature: $sig, doc: $doc, example: $ex }),*] };
}

/// Every registered function, with a one-line doc and an example.
pub const API_DOCS: &[ApiDoc] = api! {
    "deg(x) -> float" => "degrees to radians", "let a = deg(90);";
    "vec3(x, y, z) -> Vec3" => "a 3-D vector in metres (ints are fine); .x .y .z, + - * norm() dot() cross() normalized()", "let p = vec3(1.3, 0.2, 0.7);";
    "vec2(x, y) -> Vec2" => "a 2-D vector (base positions on the floor); .x .y, + - * norm()", "let b = vec2(-0.5, 0);";
    "norm(v) / dot(a, b) / cross(a, b) / normalized(v)" => "vector length, dot and cross products, unit vector (Vec3; norm also for Vec2)", "let d = (vec3(1, 2, 2) - vec3(0, 0, 0)).norm();";
    "rot_rpy(roll, pitch, yaw) -> Rot" => "a rotation from roll-pitch-yaw (rad, XYZ fixed axes); .yaw, angle(), inverse(), Rot * Rot, Rot * Vec3", "let r = rot_rpy(deg(180), 0, 0);";
    "rot_axis_angle(axis: Vec3, angle) -> Rot" => "a rotation of `angle` rad about `axis`", "let r = rot_axis_angle(vec3(0, 0, 1), deg(30));";
    "rot_identity() -> Rot" => "no rotation", "let r = rot_identity();";
    "inverse(rot | pose) / angle(rot)" => "the inverse rotation or pose; the rotation angle in rad", "let a = (rot_rpy(0, 0, 0.3).inverse() * rot_rpy(0, 0, 0.5)).angle();";
    "pose(position: Vec3 [, rotation: Rot]) -> Pose" => "a pose in the world; .position .rotation .x_axis .y_axis .z_axis, Pose * Pose, Pose * Vec3, inverse()", "let p = pose(vec3(1, 0, 0.8), rot_rpy(deg(180), 0, 0));";
    "moved(pose, displacement: Vec3) -> Pose" => "the pose shifted by a world-frame displacement", "let up = target.moved(vec3(0, 0, 0.1));";
    "offset(pose, x, y, z) -> Pose" => "the pose shifted along its own axes", "let pre = handle.offset(0, 0, -0.1);";
    "rotated(pose, rotation: Rot) -> Pose" => "the pose turned about its own origin (rotation in its own frame)", "let p = target.rotated(rot_rpy(0, 0, deg(90)));";
    "approach(target: Pose, distance) -> Pose" => "the pre-grasp pose `distance` m back along the target's z axis (the gripper's approach axis)", "let pre = approach(frame(\"door/handle\"), 0.1);";
    "frame(name) -> Pose" => "a world frame (`door/handle`, `door/hinge`) at the world's start, or a robot link at the robot's start; unknown names are errors", "const HINGE = frame(\"door/hinge\");";
    "ee() -> Pose" => "the robot's end-effector frame (the robot file's [end_effector]) at the start state", "let target = ee().moved(vec3(0.3, 0, 0));";
    "base() -> Pose" => "the robot's base frame (on the floor) at the start state", "let ahead = base() * vec3(1, 0, 0);";
    "requires_robot(names: array, why) / requires_base(kind, why)" => "a behaviour written for some robots (robot file names) or a base kind (\"diff-drive\", \"omni\"): on any other it fails to compile with `why`", "requires_base(\"diff-drive\", \"the wheel-speed cost assumes two wheels\");";
    "ready_pose() -> array" => "the arm's ready posture (rad)", "let q = ready_pose();";
    "hold() -> Track" => "hold the value measured at stage start (EE pose, base position, heading)", "ee_pose(hold())";
    "hold(value) -> Track" => "hold a fixed value", "base_position(hold(vec2(1, 0)))";
    "previous() -> Previous" => "continue the previous stage's reference of the same task, on its clock", "base_position(previous())";
    "line_to([track,] value, seconds) -> Track" => "a straight line (slerp for rotations) from where the track is to `value` in `seconds`", "ee_pose(line_to(target, 3.0))";
    "line_by([track,] displacement: Vec3, seconds) -> Track" => "a straight line by a world-frame displacement", "base_position(line_by(vec3(-0.5, 0, 0), 5.0))";
    "arc_about([track,] hinge: Pose, angle, seconds) -> Track" => "turn about the hinge frame's z axis by `angle` rad (position and orientation)", "ee_pose(hold().arc_about(frame(\"door/hinge\"), deg(-60), 6.0))";
    "arc_about(track, point: Vec3, axis: Vec3, angle, seconds) -> Track" => "turn about an axis through a point", "hold().arc_about(vec3(1, 0, 0), vec3(0, 0, 1), deg(45), 4.0)";
    "wait(track, seconds) -> Track" => "stay put for a while (via points with timing)", "hold().line_to(pre, 2.0).wait(1.0).line_to(target, 2.0)";
    "duration(track) -> float" => "total time of the track's segments (property)", "let t = line_to(target, 3.0).duration;";
    "ee_pose(track | Pose | previous()) -> Task" => "end-effector pose task (position + rotation-vector orientation error, Q = 10 I6)", "ee_pose(line_to(target, 3.0)).weight(100)";
    "ee_position(track | Vec3 | Pose) -> Task" => "end-effector position task (Q = 10 I3)", "ee_position(vec3(1.3, 0.2, 0.7))";
    "base_position(track | Vec2 | Vec3 | Pose) -> Task" => "base (x, y) task (Q = 10 I2)", "base_position(line_to(vec2(2, 0), 8.0)).weight(50)";
    "base_heading(track | angle | Pose) -> Task" => "base heading task, rad (Q = 10)", "base_heading(0.0)";
    "wheel_velocity(speed | array) -> Task" => "wheel speed task; wheel_velocity(0) locks the base (Q = 10 I)", "wheel_velocity(0.0).weight(100)";
    "posture(\"ready\" | array | previous()) -> Task" => "arm joint posture task (Q = 10 I)", "posture(\"ready\").weight(0.1)";
    "posture_hold() -> Task" => "hold the arm posture measured at stage start", "posture_hold().weight(1)";
    "weight(task, w) -> Task" => "the task's weight in the stage (>= 0; 0 = off; default 1)", "ee_pose(hold()).weight(100)";
    "ramp(task, from, seconds) -> Task" => "ramp the weight linearly from `from` to its weight over the stage's first `seconds`", "base_position(hold()).weight(50).ramp(0, 2.0)";
    "q(task, q | array) -> Task" => "the task's Q diagonal (one number for all components, or one per component)", "ee_pose(hold()).q([10, 10, 10, 1, 1, 1])";
    "named(task, name) -> Task" => "give the task its own name (two tasks of one kind)", "ee_position(target).named(\"ee_coarse\")";
    "orientation(task, \"trace\" | \"rotation_vector\") -> Task" => "the EE orientation error: the paper's trace error (1 component) or the rotation vector (3)", "ee_pose(hold()).orientation(\"trace\")";
    "name(task) -> string" => "the task's name (property)", "let n = t.name;";
    "ee_error_below(m [, rad]) -> Condition" => "the EE is within m (and rad) of the stage's EE reference", "end_when: ee_error_below(0.01)";
    "base_error_below(m) -> Condition" => "the base is within m of the stage's base reference", "end_when: base_error_below(0.05)";
    "base_near(point, m) -> Condition" => "the base is within m of a point", "end_when: base_near(vec2(2, 0), 0.1)";
    "base_beyond(point, direction) -> Condition" => "the base has crossed the line through point, going along direction", "end_when: base_beyond(vec2(1, 0), vec2(1, 0))";
    "joint_above(world_joint, value) -> Condition" => "a world joint (door hinge angle) is above a value", "end_when: joint_above(\"door/hinge\", deg(60))";
    "joint_below(world_joint, value) -> Condition" => "a world joint is below a value", "end_when: joint_below(\"door/hinge\", deg(5))";
    "grasped() -> Condition" => "the gripper holds an object", "end_when: grasped()";
    "released() -> Condition" => "the gripper holds nothing", "end_when: released()";
    "contact(body_a, body_b) -> Condition" => "two bodies touch", "end_when: contact(\"base_link\", \"door/leaf\")";
    "elapsed(seconds) -> Condition" => "at least this long into the stage", "end_when: all([elapsed(1), ee_error_below(0.01)])";
    "all([conditions]) / any([conditions]) -> Condition" => "every / at least one condition holds", "end_when: any([grasped(), elapsed(5)])";
    "negate(condition) / !condition -> Condition" => "the condition does not hold", "end_when: !grasped()";
    "when(condition, timeout) -> StartWhen" => "for `start:`: the previous stage goes on until the condition holds (at most timeout s)", "start: when(joint_above(\"door/hinge\", 1.0), 10.0)";
    "open_gripper() / close_gripper() -> Event" => "gripper events for on_start / on_end", "on_end: close_gripper()";
    "behaviour(name) -> Behaviour" => "a new behaviour; the script must end with it", "let b = behaviour(\"reach\"); b.stage(\"go\", #{ duration: 5, tasks: [ee_pose(target)] }); b";
    "stage(behaviour, name, #{...})" => "append a stage; keys: start (s or when(...)), duration, end_when + timeout, on_timeout (\"next\"|\"abort\"), tasks, on_start, on_end, manipulability, allow_contact ([obstacle names] the collision constraints leave out: contact is the point), reject_disturbances (true: the MPC estimates and compensates forces that hold the arm's joints back; not where the arm pushes against a constraint on purpose)", "b.stage(\"hold\", #{ duration: 7.0, tasks: [ee_pose(hold()).weight(100)] });";
    "manipulability(behaviour, w)" => "default weight of the manipulability term in every stage (default 0.01; 0 = off)", "b.manipulability(0.0);";
    "name(behaviour) -> string / stage_count(behaviour) -> int" => "the behaviour's name and number of stages", "print(b.stage_count());";
};

/// The script API as Markdown: every function with its doc and an example.
pub fn api_reference() -> String {
    let mut out = String::from(
        "# wbmpc behaviour API\n\nA behaviour script returns a `Behaviour` built with `behaviour(name)` and `b.stage(...)`. \
         Numbers may be ints or floats; units are SI (m, rad, s). Imports: `import \"name\" as lib;` resolves over the \
         behaviour's folder, --lib-path folders, WBMPC_BEHAVIOUR_PATH, then the project stdlib/.\n\n",
    );
    for d in API_DOCS {
        out.push_str(&format!(
            "- `{}`: {}\n  e.g. `{}`\n",
            d.signature, d.doc, d.example
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every function registered in this file has an entry in API_DOCS (operators, printing and
    /// property getters are documented with their types).
    #[test]
    fn every_registered_function_is_documented() {
        let source = include_str!("api.rs");
        let documented: Vec<&str> = API_DOCS
            .iter()
            .flat_map(|d| d.signature.split(" / "))
            .map(|s| s.split(['(', ' ']).next().unwrap_or(""))
            .collect();
        let mut missing = Vec::new();
        for chunk in source.split("register_fn(\"").skip(1) {
            let name = chunk.split('"').next().unwrap_or("");
            if ["+", "-", "*", "!", "to_string", "to_debug"].contains(&name) {
                continue;
            }
            if !documented.contains(&name) && !missing.contains(&name) {
                missing.push(name);
            }
        }
        assert!(
            missing.is_empty(),
            "undocumented script functions: {missing:?}"
        );
        let reference = api_reference();
        for d in API_DOCS {
            assert!(reference.contains(d.signature) && reference.contains(d.example));
        }
    }

    #[test]
    fn suggestions_find_near_misses_only() {
        assert_eq!(
            suggest("duraton", STAGE_KEYS.iter().copied()),
            " (did you mean 'duration'?)"
        );
        assert_eq!(suggest("xyzzy", STAGE_KEYS.iter().copied()), "");
        assert_eq!(edit_distance("kitten", "sitting"), 3);
    }
}
