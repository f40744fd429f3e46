//! Argument coercion: script values (ints or floats, vectors, poses) checked and turned into what
//! the API functions need, with errors that name the argument; the script types' names.
use crate::defs::*;
use crate::error::Origin;
use nalgebra::{Isometry3, UnitQuaternion, Vector2, Vector3};
use rhai::{Dynamic, EvalAltResult, Position};

pub(crate) type Res<T> = Result<T, Box<EvalAltResult>>;

// The script names of the API's types, used in the plugin modules' signatures (`wbmpc doc`).
pub(crate) type Vec3 = Vector3<f64>;
pub(crate) type Vec2 = Vector2<f64>;
pub(crate) type Rot = UnitQuaternion<f64>;
pub(crate) type Pose = Isometry3<f64>;
pub(crate) type Track = TrackDef;
pub(crate) type Task = TaskDef;
pub(crate) type Condition = CondDef;
pub(crate) type Event = EventDef;
pub(crate) type Previous = PreviousRef;
pub(crate) type Behaviour = BehaviourDef;

/// Register the API's types under their script names.
pub(crate) fn register_types(engine: &mut rhai::Engine) {
    engine
        .register_type_with_name::<Vec3>("Vec3")
        .register_type_with_name::<Vec2>("Vec2")
        .register_type_with_name::<Rot>("Rot")
        .register_type_with_name::<Pose>("Pose")
        .register_type_with_name::<Track>("Track")
        .register_type_with_name::<Task>("Task")
        .register_type_with_name::<Condition>("Condition")
        .register_type_with_name::<StartWhen>("StartWhen")
        .register_type_with_name::<Event>("Event")
        .register_type_with_name::<Previous>("Previous")
        .register_type_with_name::<Behaviour>("Behaviour");
}

/// A runtime error at the call (Rhai fills in the position).
pub(crate) fn rt(msg: impl Into<String>) -> Box<EvalAltResult> {
    EvalAltResult::ErrorRuntime(Dynamic::from(msg.into()), Position::NONE).into()
}

/// A runtime error at a given position.
pub(crate) fn rt_at(msg: impl Into<String>, pos: Position) -> Box<EvalAltResult> {
    EvalAltResult::ErrorRuntime(Dynamic::from(msg.into()), pos).into()
}

/// A Rhai position for an origin (Rhai counts in u16; a line past that falls back to the call).
pub(crate) fn rhai_pos(o: &Origin) -> Option<Position> {
    let line = u16::try_from(o.line).ok().filter(|l| *l > 0)?;
    let col = u16::try_from(o.col).ok()?;
    Some(Position::new(line, col))
}

/// A friendly name of a script value's type.
pub(crate) fn type_of(d: &Dynamic) -> String {
    if d.is::<Pose>() {
        "Pose".into()
    } else if d.is::<Vec3>() {
        "Vec3".into()
    } else if d.is::<Vec2>() {
        "Vec2".into()
    } else if d.is::<Rot>() {
        "Rot".into()
    } else if d.is::<Track>() {
        "Track".into()
    } else if d.is::<Task>() {
        "Task".into()
    } else if d.is::<Condition>() {
        "Condition".into()
    } else if d.is::<Event>() {
        "Event".into()
    } else if d.is::<Behaviour>() {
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

pub(crate) fn finite(d: &Dynamic, what: &str) -> Res<f64> {
    let v = num(d, what)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(rt(format!("{what} is {v}: it must be finite")))
    }
}

pub(crate) fn positive(d: &Dynamic, what: &str) -> Res<f64> {
    let v = finite(d, what)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(rt(format!("{what} is {v}: it must be > 0")))
    }
}

pub(crate) fn non_negative(d: &Dynamic, what: &str) -> Res<f64> {
    let v = num(d, what)?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(rt(format!("{what} is {v}: it must be finite and >= 0")))
    }
}

pub(crate) fn key_value(d: &Dynamic) -> Option<KeyValue> {
    if let Some(p) = d.clone().try_cast::<Pose>() {
        Some(KeyValue::Pose(p))
    } else if let Some(v) = d.clone().try_cast::<Vec3>() {
        Some(KeyValue::Vec3(v))
    } else if let Some(v) = d.clone().try_cast::<Vec2>() {
        Some(KeyValue::Vec2(v))
    } else if let Some(arr) = d.clone().try_cast::<rhai::Array>() {
        let q: Option<Vec<f64>> = arr.iter().map(|x| num(x, "").ok()).collect();
        q.map(KeyValue::Joints)
    } else {
        num(d, "").ok().map(KeyValue::Num)
    }
}

pub(crate) fn key_value_or_err(d: &Dynamic, what: &str) -> Res<KeyValue> {
    let v = key_value(d).ok_or_else(|| {
        rt(format!(
            "{what} must be a Pose, Vec3, Vec2, number or joint array, got {}",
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
        KeyValue::Joints(q) => q.iter().all(|x| x.is_finite()),
    };
    if ok {
        Ok(v)
    } else {
        Err(rt(format!("{what} has a NaN or infinite component")))
    }
}

pub(crate) fn vec3_of(d: &Dynamic, what: &str) -> Res<Vec3> {
    match key_value(d) {
        Some(KeyValue::Vec3(v)) if v.iter().all(|x| x.is_finite()) => Ok(v),
        Some(KeyValue::Vec3(_)) => Err(rt(format!("{what} has a NaN or infinite component"))),
        _ => Err(rt(format!("{what} must be a Vec3, got {}", type_of(d)))),
    }
}

pub(crate) fn point2_of(d: &Dynamic, what: &str) -> Res<Vec2> {
    match key_value_or_err(d, what)? {
        KeyValue::Vec2(v) => Ok(v),
        KeyValue::Vec3(v) => Ok(v.xy()),
        KeyValue::Pose(p) => Ok(p.translation.vector.xy()),
        other => Err(rt(format!(
            "{what} must be a Vec2, Vec3 or Pose, got a {}",
            other.type_name()
        ))),
    }
}
