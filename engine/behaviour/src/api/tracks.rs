//! Tracks: a reference's start value and timed segments (lines, arcs, waits) as scripts write
//! them, and their conversion into the plan's typed tracks once a task says what they move.
use crate::api::coerce::{finite, key_value, positive, rt, type_of, Pose, Res, Vec3};
use crate::defs::{KeyValue, SegDef, TrackDef};
use crate::plan::{Segment, SegmentKind, Track};
use nalgebra::{Unit, Vector2};
use rhai::plugin::*;

/// Tracks.
#[export_module]
pub(crate) mod tracks {
    use super::{arc, push, start};
    use crate::api::coerce::{finite, key_value_or_err, rt, vec3_of, Previous, Res, Track};
    use crate::defs::SegDef;
    use nalgebra::Unit;
    use rhai::Dynamic;

    /// Hold the value measured at the stage start (EE pose, base position, heading).
    /// ```rhai
    /// ee_pose(hold())
    /// ```
    #[rhai_fn(name = "hold")]
    pub fn hold_measured() -> Track {
        start(None)
    }
    /// Hold a fixed value.
    /// ```rhai
    /// base_position(hold(vec2(1, 0)))
    /// ```
    #[rhai_fn(return_raw)]
    pub fn hold(value: Dynamic) -> Res<Track> {
        Ok(start(Some(key_value_or_err(&value, "hold(value)")?)))
    }
    /// Continue the previous stage's reference of the same task, on its clock.
    /// ```rhai
    /// base_position(previous())
    /// ```
    pub fn previous() -> Previous {
        crate::defs::PreviousRef
    }
    /// A straight line (slerp for rotations) from where the track is to `value` in `seconds`;
    /// without a track it starts from the value measured at the stage start.
    /// ```rhai
    /// ee_pose(line_to(target, 3.0))
    /// ```
    #[rhai_fn(name = "line_to", return_raw, pure)]
    pub fn line_to_after(track: &mut Track, value: Dynamic, seconds: Dynamic) -> Res<Track> {
        let v = key_value_or_err(&value, "line_to target")?;
        push(track, &seconds, SegDef::LineTo(v))
    }
    #[rhai_fn(name = "line_to", return_raw)]
    pub fn line_to(value: Dynamic, seconds: Dynamic) -> Res<Track> {
        line_to_after(&mut start(None), value, seconds)
    }
    /// A straight line by a world-frame displacement (positions only).
    /// ```rhai
    /// base_position(line_by(vec3(-0.5, 0, 0), 5.0))
    /// ```
    #[rhai_fn(name = "line_by", return_raw, pure)]
    pub fn line_by_after(track: &mut Track, displacement: Dynamic, seconds: Dynamic) -> Res<Track> {
        let v = vec3_of(&displacement, "line_by displacement")?;
        push(track, &seconds, SegDef::LineBy(v))
    }
    #[rhai_fn(name = "line_by", return_raw)]
    pub fn line_by(displacement: Dynamic, seconds: Dynamic) -> Res<Track> {
        line_by_after(&mut start(None), displacement, seconds)
    }
    /// Turn about the hinge frame's z axis by `angle` rad (position and orientation), or about an
    /// `axis` through a `point`.
    /// ```rhai
    /// ee_pose(hold().arc_about(frame("door/hinge"), deg(-60), 6.0))
    /// ```
    /// ```rhai
    /// hold().arc_about(vec3(1, 0, 0), vec3(0, 0, 1), deg(45), 4.0)
    /// ```
    #[rhai_fn(name = "arc_about", return_raw, pure)]
    pub fn arc_about_after(
        track: &mut Track,
        hinge: Dynamic,
        angle: Dynamic,
        seconds: Dynamic,
    ) -> Res<Track> {
        let seg = arc(&hinge, &angle)?;
        push(track, &seconds, seg)
    }
    #[rhai_fn(name = "arc_about", return_raw, pure)]
    pub fn arc_about_axis(
        track: &mut Track,
        point: Dynamic,
        axis: Dynamic,
        angle: Dynamic,
        seconds: Dynamic,
    ) -> Res<Track> {
        let point = vec3_of(&point, "arc point")?;
        let axis = Unit::try_new(vec3_of(&axis, "arc axis")?, 1e-12)
            .ok_or_else(|| rt("arc axis must not be zero"))?;
        let angle = finite(&angle, "arc angle")?;
        push(track, &seconds, SegDef::Arc { point, axis, angle })
    }
    #[rhai_fn(name = "arc_about", return_raw)]
    pub fn arc_about(hinge: Dynamic, angle: Dynamic, seconds: Dynamic) -> Res<Track> {
        arc_about_after(&mut start(None), hinge, angle, seconds)
    }
    /// Stay put for a while (via points with timing).
    /// ```rhai
    /// hold().line_to(pre, 2.0).wait(1.0).line_to(target, 2.0)
    /// ```
    #[rhai_fn(return_raw, pure)]
    pub fn wait(track: &mut Track, seconds: Dynamic) -> Res<Track> {
        push(track, &seconds, SegDef::Wait)
    }
    /// The total time of the track's segments, s.
    /// ```rhai
    /// let t = line_to(target, 3.0).duration;
    /// ```
    #[rhai_fn(get = "duration", pure)]
    pub fn duration(track: &mut Track) -> f64 {
        track.segments.iter().map(|(d, _)| d).sum::<f64>()
    }
}

fn start(value: Option<KeyValue>) -> TrackDef {
    TrackDef {
        start: value,
        segments: vec![],
    }
}

/// Append a segment and return the track (scripts chain segments: `hold().line_to(..).wait(..)`).
fn push(t: &mut TrackDef, duration: &Dynamic, seg: SegDef) -> Res<TrackDef> {
    let d = positive(duration, "segment duration")?;
    t.segments.push((d, seg));
    Ok(t.clone())
}

fn arc(frame: &Dynamic, angle: &Dynamic) -> Res<SegDef> {
    let f = frame.clone().try_cast::<Pose>().ok_or_else(|| {
        rt(format!(
            "arc_about needs the hinge frame (a Pose), got {}",
            type_of(frame)
        ))
    })?;
    let axis = Unit::new_normalize(f.rotation * Vec3::z());
    Ok(SegDef::Arc {
        point: f.translation.vector,
        axis,
        angle: finite(angle, "arc angle")?,
    })
}

/// A track from a Track or a plain value (held).
pub(crate) fn track_of(d: &Dynamic) -> Option<TrackDef> {
    if let Some(t) = d.clone().try_cast::<TrackDef>() {
        return Some(t);
    }
    key_value(d).map(|v| start(Some(v)))
}

/// The plan's track of `task`, its keypoints converted by `conv`; `line_by_ok` for positions.
pub(crate) fn convert_track<V: Copy>(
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

pub(crate) fn to_pose(v: &KeyValue) -> Result<Pose, String> {
    match v {
        KeyValue::Pose(p) => Ok(*p),
        other => Err(format!(
            "must be a Pose (use pose(position, rotation)), got a {}",
            other.type_name()
        )),
    }
}

pub(crate) fn to_position_pose(v: &KeyValue) -> Result<Pose, String> {
    match v {
        KeyValue::Pose(p) => Ok(*p),
        KeyValue::Vec3(p) => Ok(Pose::translation(p.x, p.y, p.z)),
        other => Err(format!(
            "must be a Vec3 or Pose, got a {}",
            other.type_name()
        )),
    }
}

pub(crate) fn to_point2(v: &KeyValue) -> Result<Vector2<f64>, String> {
    match v {
        KeyValue::Vec2(p) => Ok(*p),
        KeyValue::Vec3(p) => Ok(p.xy()),
        KeyValue::Pose(p) => Ok(p.translation.vector.xy()),
        KeyValue::Num(_) => Err("must be a Vec2, Vec3 or Pose, got a number".into()),
    }
}

pub(crate) fn to_heading(v: &KeyValue) -> Result<f64, String> {
    match v {
        KeyValue::Num(x) => Ok(*x),
        KeyValue::Pose(p) => Ok(p.rotation.euler_angles().2),
        other => Err(format!(
            "must be an angle (rad) or a Pose, got a {}",
            other.type_name()
        )),
    }
}
