//! Tracks: a reference's start value and timed segments (lines, arcs, waits) as scripts write
//! them, and their conversion into the plan's typed tracks once a task says what they move.
use crate::api::coerce::{finite, key_value, positive, rt, type_of, Pose, Res, Vec3};
use crate::defs::{KeyValue, SegDef, TrackDef};
use crate::plan::{PostureTrack, Segment, SegmentKind, Track};
use nalgebra::{DVector, Unit, Vector2};
use rhai::plugin::*;

/// Tracks.
#[export_module]
pub(crate) mod tracks {
    use super::{arc, path_legs, push, start};
    use crate::api::coerce::{finite, key_value_or_err, rt, vec3_of, Previous, Res, Track};
    use crate::defs::SegDef;
    use nalgebra::Unit;
    use rhai::{Array, Dynamic};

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
    /// Move the position `angle` rad around the axis `axis` through `centre` in `seconds`, keeping
    /// the orientation (a wipe along a circle; `arc_about` turns the orientation too). Without a
    /// track it starts from the value measured at the stage start.
    /// ```rhai
    /// ee_position(circle_about(ee().position + vec3(0, 0.1, 0), vec3(0, 0, 1), deg(360), 8.0))
    /// ```
    /// ```rhai
    /// hold().line_to(ee().moved(vec3(0.1, 0, 0)), 2.0).circle_about(ee().position, vec3(0, 0, 1), deg(90), 3.0)
    /// ```
    #[rhai_fn(name = "circle_about", return_raw, pure)]
    pub fn circle_about_after(
        track: &mut Track,
        centre: Dynamic,
        axis: Dynamic,
        angle: Dynamic,
        seconds: Dynamic,
    ) -> Res<Track> {
        let point = vec3_of(&centre, "circle centre")?;
        let axis = Unit::try_new(vec3_of(&axis, "circle axis")?, 1e-12)
            .ok_or_else(|| rt("circle axis must not be zero"))?;
        let angle = finite(&angle, "circle angle")?;
        push(track, &seconds, SegDef::Circle { point, axis, angle })
    }
    #[rhai_fn(name = "circle_about", return_raw)]
    pub fn circle_about(
        centre: Dynamic,
        axis: Dynamic,
        angle: Dynamic,
        seconds: Dynamic,
    ) -> Res<Track> {
        circle_about_after(&mut start(None), centre, axis, angle, seconds)
    }
    /// A polyline through `points` (Pose, Vec3 or Vec2) at `speed` m/s: each leg takes its length
    /// divided by the speed. Alone it starts at the first point; after a track it starts where the
    /// track ends (its last fixed keypoint).
    /// ```rhai
    /// let c = ee().position;
    /// ee_position(path([c, c + vec3(0.1, 0, 0), c + vec3(0.1, 0.1, 0), c], 0.05))
    /// ```
    /// ```rhai
    /// let p = ee();
    /// ee_pose(line_to(p, 1.0).path([p.moved(vec3(0, 0.1, 0)), p.moved(vec3(0, 0.1, -0.1))], 0.1))
    /// ```
    #[rhai_fn(name = "path", return_raw, pure)]
    pub fn path_after(track: &mut Track, points: Array, speed: Dynamic) -> Res<Track> {
        let from = super::last_point(track).ok_or_else(|| {
            rt("path after this track: its end is not a fixed point (it follows a measured start, an arc or a circle); end it with line_to(point, seconds) first")
        })?;
        for (seconds, v) in path_legs(&from, &points, &speed)? {
            track.segments.push((seconds, SegDef::LineTo(v)));
        }
        Ok(track.clone())
    }
    #[rhai_fn(name = "path", return_raw)]
    pub fn path(points: Array, speed: Dynamic) -> Res<Track> {
        let Some(first) = points.first() else {
            return Err(rt("path([]) needs at least two points"));
        };
        if points.len() < 2 {
            return Err(rt(
                "path needs at least two points (one point: hold(point))",
            ));
        }
        let first = key_value_or_err(first, "path point 1")?;
        let mut track = start(Some(first));
        path_after(&mut track, points[1..].to_vec(), speed)
    }
    /// The track's values are relative to the robot's base and move with it: an EE pose the arm
    /// keeps while the base drives (a carry pose), or an arm-only skill that works wherever the
    /// base stands. A measured start is the EE measured relative to the base; fixed keypoints are in
    /// the base frame (`ee_in_base()` is the EE there at the start). EE tasks only.
    /// ```rhai
    /// ee_pose(hold().in_base()).weight(50)
    /// ```
    /// ```rhai
    /// ee_pose(line_to(ee_in_base().moved(vec3(0, 0, 0.1)), 2.0).in_base())
    /// ```
    #[rhai_fn(pure)]
    pub fn in_base(track: &mut Track) -> Track {
        track.in_base = true;
        track.clone()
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
        in_base: false,
    }
}

/// Where a track ends, when that is a fixed keypoint (a wait keeps the previous one).
fn last_point(t: &TrackDef) -> Option<KeyValue> {
    for (_, seg) in t.segments.iter().rev() {
        match seg {
            SegDef::Wait => continue,
            SegDef::LineTo(v) => return Some(v.clone()),
            _ => return None,
        }
    }
    t.start.clone()
}

/// The legs of a path from `from` through `points` at `speed` m/s: (seconds, point) each.
fn path_legs(from: &KeyValue, points: &[Dynamic], speed: &Dynamic) -> Res<Vec<(f64, KeyValue)>> {
    let speed = positive(speed, "path speed (m/s)")?;
    let mut at = from.position().ok_or_else(|| {
        rt(format!(
            "a path is timed by distance: it cannot start from a {}",
            from.type_name()
        ))
    })?;
    let mut legs = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        let v = crate::api::coerce::key_value_or_err(p, &format!("path point {}", i + 1))?;
        let next = v.position().ok_or_else(|| {
            rt(format!(
                "path point {} is a {}: a path goes through a Pose, Vec3 or Vec2",
                i + 1,
                v.type_name()
            ))
        })?;
        let length = (next - at).norm();
        if length < 1e-9 {
            return Err(rt(format!(
                "path point {} is where the path already is ({:.3}, {:.3}, {:.3}): a leg needs a length to be timed by speed",
                i + 1,
                next.x,
                next.y,
                next.z
            )));
        }
        legs.push((length / speed, v));
        at = next;
    }
    Ok(legs)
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
            SegDef::Circle { point, axis, angle } => SegmentKind::Circle {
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
        other => Err(format!(
            "must be a Vec2, Vec3 or Pose, got a {}",
            other.type_name()
        )),
    }
}

/// A script track of joint arrays as the plan's posture track (`check` turns each array into a
/// posture within the limits).
pub(crate) fn convert_posture_track(
    t: &TrackDef,
    check: impl Fn(&[f64], &str) -> Res<DVector<f64>>,
) -> Res<PostureTrack> {
    let q_of = |v: &KeyValue, what: &str| match v {
        KeyValue::Joints(q) => check(q, what),
        other => Err(rt(format!(
            "posture: {what} must be a joint array, got a {}",
            other.type_name()
        ))),
    };
    let start = t.start.as_ref().map(|v| q_of(v, "the start")).transpose()?;
    let mut segments = Vec::with_capacity(t.segments.len());
    for (i, (duration, seg)) in t.segments.iter().enumerate() {
        let to = match seg {
            SegDef::LineTo(v) => Some(q_of(v, &format!("keypoint {}", i + 1))?),
            SegDef::Wait => None,
            _ => {
                return Err(rt(
                    "posture tracks take line_to(joint array, seconds) and wait(seconds) only",
                ))
            }
        };
        segments.push((*duration, to));
    }
    Ok(PostureTrack { start, segments })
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
