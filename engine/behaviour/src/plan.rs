//! The compiled, purely numeric plan: tasks, stages with their timing rules, weight schedules and
//! reference tracks. No Rhai in here; a `Plan` is immutable, `Send + Sync`, and evaluated by the runner.
use crate::error::Origin;
use nalgebra::{DVector, Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector2, Vector3};
use std::path::PathBuf;
use wbmpc_core::ocp::{TaskId, TaskKind, TaskReference, TaskSpec};

/// A validated plan compiled from a behaviour script.
#[derive(Clone, Debug)]
pub struct Plan {
    pub(crate) name: String,
    pub(crate) tasks: Vec<TaskSpec>,
    pub(crate) stages: Vec<Stage>,
    pub(crate) version: u64,
    pub(crate) files: Vec<PathBuf>,
    pub(crate) n_arm: usize,
    pub(crate) n_base_u: usize,
    /// what the compile warned about (a library without a manifest)
    pub(crate) warnings: Vec<String>,
}

impl Plan {
    /// The behaviour's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The union of tasks over all stages; the controller is built for these.
    pub fn tasks(&self) -> &[TaskSpec] {
        &self.tasks
    }
    pub fn stages(&self) -> &[Stage] {
        &self.stages
    }
    pub fn stage_index(&self, name: &str) -> Option<usize> {
        self.stages.iter().position(|s| s.name == name)
    }
    /// Content hash over the script, its imports and the API version.
    pub fn version(&self) -> u64 {
        self.version
    }
    /// `version()` as 16 hex digits, as logged.
    pub fn version_hex(&self) -> String {
        format!("{:016x}", self.version)
    }
    /// The behaviour file first, then every imported file.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
    pub fn n_arm(&self) -> usize {
        self.n_arm
    }
    /// What the compile warned about (each also logged at WARN when it was compiled).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// A reference of the right variant and size for `task` (to preallocate `HorizonParams`).
    pub fn placeholder_reference(&self, task: &TaskSpec) -> TaskReference {
        placeholder(&task.kind, self.n_arm, self.n_base_u)
    }
}

pub(crate) fn placeholder(kind: &TaskKind, n_arm: usize, n_base_u: usize) -> TaskReference {
    match kind {
        TaskKind::EePose { .. } | TaskKind::EePosition => {
            TaskReference::Pose(Isometry3::identity())
        }
        TaskKind::BasePosition => TaskReference::Position2(Vector2::zeros()),
        TaskKind::BaseHeading => TaskReference::Heading(0.0),
        TaskKind::WheelVelocity => TaskReference::Velocity(DVector::zeros(n_base_u)),
        TaskKind::Posture => TaskReference::Posture(DVector::zeros(n_arm)),
    }
}

/// One phase of a behaviour.
#[derive(Clone, Debug)]
pub struct Stage {
    pub name: String,
    pub end: EndRule,
    /// once it holds, the behaviour finishes as failed (checked before `end`)
    pub abort_when: Option<Condition>,
    pub tasks: Vec<StageTask>,
    /// per plan task: index into `tasks`, or None when the task is off in this stage
    pub(crate) slot: Vec<Option<usize>>,
    pub on_start: Vec<GripperCommand>,
    pub on_end: Vec<GripperCommand>,
    /// weight of the manipulability term in this stage (0 = off)
    pub manipulability_weight: f64,
    /// world obstacles the collision constraints leave out here (contact is the point)
    pub allow_contact: Vec<String>,
    /// the MPC estimates and compensates the arm joints' velocity offsets here (HorizonParams)
    pub reject_disturbances: bool,
    /// where the stage was declared
    pub origin: Origin,
}

impl Stage {
    /// The stage's entry for plan task `task`, if it is active here.
    pub fn task(&self, task: TaskId) -> Option<&StageTask> {
        self.slot
            .get(task.0)
            .copied()
            .flatten()
            .map(|i| &self.tasks[i])
    }
    /// The fixed duration, if the stage ends on time.
    pub fn duration(&self) -> Option<f64> {
        match self.end {
            EndRule::After(d) => Some(d),
            _ => None,
        }
    }
}

/// How a stage ends.
#[derive(Clone, Debug)]
pub enum EndRule {
    /// runs until the behaviour is replaced (only the last stage)
    Never,
    /// after this many seconds
    After(f64),
    /// when the condition holds, checked from `earliest` s into the stage; gives up after `timeout` s
    When {
        condition: Condition,
        earliest: f64,
        timeout: f64,
        on_timeout: OnTimeout,
    },
}

/// What a stage whose condition never held does at its timeout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnTimeout {
    /// go on with the next stage
    Next,
    /// finish the behaviour as failed (the run loop holds the robot)
    Abort,
}

/// Gripper commands fired at stage boundaries (`Open` or `Close`): the robot's own command type.
pub use wbmpc_core::GripperCommand;

/// A task active in a stage: its weight over the stage and its reference.
#[derive(Clone, Debug)]
pub struct StageTask {
    pub task: TaskId,
    pub weight: WeightSchedule,
    pub reference: Reference,
    /// the stage whose start (time and measured snapshot) the reference is relative to; the stage
    /// itself unless the script said `previous()` to continue an earlier stage's reference
    pub anchor: usize,
    /// where the task was made in the script
    pub origin: Origin,
}

/// w(s) for s seconds into the stage: `from` ramping linearly to `value` over `ramp_s` (0 = constant).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WeightSchedule {
    pub value: f64,
    pub from: f64,
    pub ramp_s: f64,
}

impl WeightSchedule {
    pub fn constant(value: f64) -> Self {
        WeightSchedule {
            value,
            from: value,
            ramp_s: 0.0,
        }
    }
    pub fn at(&self, s: f64) -> f64 {
        if self.ramp_s <= 0.0 || s >= self.ramp_s {
            self.value
        } else if s <= 0.0 {
            self.from
        } else {
            self.from + (self.value - self.from) * (s / self.ramp_s)
        }
    }
}

/// The reference of one task in one stage.
#[derive(Clone, Debug)]
pub enum Reference {
    /// EE pose in the world (EePose, EePosition)
    Pose(Track<Isometry3<f64>>),
    /// EE pose relative to the base, `base_from_ee`: it moves with the base (a carry pose, an
    /// arm-only skill); a measured start is the EE measured relative to the base
    PoseInBase(Track<Isometry3<f64>>),
    /// base (x, y)
    Position2(Track<Vector2<f64>>),
    /// base heading
    Heading(Track<f64>),
    /// constant wheel speeds / base velocities
    Velocity(DVector<f64>),
    /// arm posture: a track of joint arrays (held, or lines between postures)
    Posture(PostureTrack),
}

impl Reference {
    /// How long the reference moves after its anchor's start, s (0 for constant references).
    pub fn duration(&self) -> f64 {
        match self {
            Reference::Pose(t) | Reference::PoseInBase(t) => t.duration(),
            Reference::Position2(t) => t.duration(),
            Reference::Heading(t) => t.duration(),
            Reference::Posture(t) => t.duration(),
            Reference::Velocity(_) => 0.0,
        }
    }
}

/// A reference over time: a start value (fixed, or measured at the anchor stage's start) followed by
/// timed segments; after the last segment it holds its end value.
#[derive(Clone, Debug, PartialEq)]
pub struct Track<V> {
    /// None = the value measured at the anchor stage's start
    pub start: Option<V>,
    pub segments: Vec<Segment<V>>,
}

/// An arm posture over time: a start (fixed, or None = measured at the anchor stage's start) and
/// timed segments, each a straight line in joint space to a posture (`Some`) or a wait (`None`);
/// after the last segment it holds its end. Joint arrays are not `Copy`, so it writes in place.
#[derive(Clone, Debug, PartialEq)]
pub struct PostureTrack {
    pub start: Option<DVector<f64>>,
    pub segments: Vec<(f64, Option<DVector<f64>>)>,
}

impl PostureTrack {
    /// Hold one posture (None: the one measured at the stage start).
    pub fn hold(q: Option<DVector<f64>>) -> Self {
        PostureTrack {
            start: q,
            segments: Vec::new(),
        }
    }
    /// Total duration of the segments, s.
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(|(d, _)| d).sum()
    }
    /// Write the posture `s` seconds after the anchor's start into `out` (same length as
    /// `measured`, the posture measured then). No allocation.
    pub fn write_at(&self, s: f64, measured: &DVector<f64>, out: &mut DVector<f64>) {
        let mut from = self.start.as_ref().unwrap_or(measured);
        let mut t0 = 0.0;
        for (duration, to) in &self.segments {
            let Some(to) = to else {
                t0 += duration;
                if s < t0 {
                    break;
                }
                continue;
            };
            if s < t0 + duration {
                let frac = if *duration > 0.0 {
                    ((s - t0) / duration).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                for i in 0..out.len().min(from.len()).min(to.len()) {
                    out[i] = from[i] + (to[i] - from[i]) * frac;
                }
                return;
            }
            from = to;
            t0 += duration;
        }
        if out.len() == from.len() {
            out.copy_from(from);
        }
    }
}

/// One piece of a track, `duration` seconds long.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment<V> {
    pub duration: f64,
    pub kind: SegmentKind<V>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum SegmentKind<V> {
    /// straight line (slerp for rotations) to a value
    LineTo(V),
    /// straight line by a world-frame displacement
    LineBy(Vector3<f64>),
    /// rotation by `angle` about the axis through `point` along `axis` (a door hinge)
    Arc {
        point: Vector3<f64>,
        axis: Unit<Vector3<f64>>,
        angle: f64,
    },
    /// the position turns by `angle` about the axis through `point` along `axis`, the orientation
    /// stays (a wipe along a circle)
    Circle {
        point: Vector3<f64>,
        axis: Unit<Vector3<f64>>,
        angle: f64,
    },
    /// stay put
    Wait,
}

/// Values a track can carry.
pub trait TrackValue: Copy {
    fn lerp(&self, other: &Self, s: f64) -> Self;
    fn displaced(&self, d: &Vector3<f64>) -> Self;
    fn rotated_about(&self, point: &Vector3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Self;
    /// The position turned about the axis, the orientation (if any) kept.
    fn circled_about(&self, point: &Vector3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Self;
    fn is_finite(&self) -> bool;
}

impl TrackValue for Isometry3<f64> {
    fn lerp(&self, other: &Self, s: f64) -> Self {
        let p = self.translation.vector.lerp(&other.translation.vector, s);
        let r = self
            .rotation
            .try_slerp(&other.rotation, s, 1e-9)
            .unwrap_or(if s < 0.5 {
                self.rotation
            } else {
                other.rotation
            });
        Isometry3::from_parts(Translation3::from(p), r)
    }
    fn displaced(&self, d: &Vector3<f64>) -> Self {
        Isometry3::from_parts(
            Translation3::from(self.translation.vector + d),
            self.rotation,
        )
    }
    fn rotated_about(&self, point: &Vector3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Self {
        let r = UnitQuaternion::from_axis_angle(axis, angle);
        let p = point + r * (self.translation.vector - point);
        Isometry3::from_parts(Translation3::from(p), r * self.rotation)
    }
    fn circled_about(&self, point: &Vector3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Self {
        let r = UnitQuaternion::from_axis_angle(axis, angle);
        let p = point + r * (self.translation.vector - point);
        Isometry3::from_parts(Translation3::from(p), self.rotation)
    }
    fn is_finite(&self) -> bool {
        self.translation.vector.iter().all(|v| v.is_finite())
            && self.rotation.coords.iter().all(|v| v.is_finite())
    }
}

impl TrackValue for Vector2<f64> {
    fn lerp(&self, other: &Self, s: f64) -> Self {
        Vector2::lerp(self, other, s)
    }
    fn displaced(&self, d: &Vector3<f64>) -> Self {
        self + d.xy()
    }
    fn rotated_about(&self, point: &Vector3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Self {
        let r = UnitQuaternion::from_axis_angle(axis, angle);
        let p = Point3::new(self.x, self.y, point.z);
        let q = point + r * (p.coords - point);
        q.xy()
    }
    fn circled_about(&self, point: &Vector3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Self {
        self.rotated_about(point, axis, angle)
    }
    fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
}

impl TrackValue for f64 {
    fn lerp(&self, other: &Self, s: f64) -> Self {
        self + (other - self) * s
    }
    fn displaced(&self, _d: &Vector3<f64>) -> Self {
        *self
    }
    fn rotated_about(&self, _point: &Vector3<f64>, axis: &Unit<Vector3<f64>>, angle: f64) -> Self {
        self + angle * axis.z
    }
    fn circled_about(
        &self,
        _point: &Vector3<f64>,
        _axis: &Unit<Vector3<f64>>,
        _angle: f64,
    ) -> Self {
        *self
    }
    fn is_finite(&self) -> bool {
        f64::is_finite(*self)
    }
}

impl<V: TrackValue> SegmentKind<V> {
    /// The value `s` in [0, 1] of the way through this segment, starting from `from`.
    fn at(&self, from: &V, s: f64) -> V {
        match self {
            SegmentKind::LineTo(to) => from.lerp(to, s),
            SegmentKind::LineBy(d) => from.displaced(&(d * s)),
            SegmentKind::Arc { point, axis, angle } => from.rotated_about(point, axis, angle * s),
            SegmentKind::Circle { point, axis, angle } => {
                from.circled_about(point, axis, angle * s)
            }
            SegmentKind::Wait => *from,
        }
    }
}

impl<V: TrackValue> Track<V> {
    /// The value `s` seconds after the anchor's start, with `measured` the value measured then.
    /// Walks the segments (a handful): no allocation.
    pub fn at(&self, s: f64, measured: &V) -> V {
        let mut from = self.start.unwrap_or(*measured);
        let mut t0 = 0.0;
        for seg in &self.segments {
            if s < t0 + seg.duration {
                let frac = if seg.duration > 0.0 {
                    ((s - t0) / seg.duration).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                return seg.kind.at(&from, frac);
            }
            from = seg.kind.at(&from, 1.0);
            t0 += seg.duration;
        }
        from
    }
    /// Total duration of the segments.
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(|s| s.duration).sum()
    }
    /// Every fixed keypoint value with the time it is reached (for reach checks), when the track does
    /// not depend on a measured start.
    pub fn keypoints(&self) -> Vec<(f64, V)> {
        let Some(start) = self.start else {
            return self
                .segments
                .iter()
                .scan(0.0, |t, seg| {
                    *t += seg.duration;
                    Some((*t, seg))
                })
                .filter_map(|(t, seg)| match &seg.kind {
                    SegmentKind::LineTo(v) => Some((t, *v)),
                    _ => None,
                })
                .collect();
        };
        let mut out = vec![(0.0, start)];
        let mut t = 0.0;
        for seg in &self.segments {
            t += seg.duration;
            out.push((t, self.at(t, &start)));
        }
        out
    }
}

/// A predicate on the measured state, evaluated natively (no script) once per tick.
#[derive(Clone, Debug, PartialEq)]
pub enum Condition {
    /// EE within `position_m` (and `rotation_rad`) of the stage's EE target (`moving` false: the end
    /// value of its track) or of its moving reference now (`moving` true)
    EeError {
        position_m: f64,
        rotation_rad: f64,
        task: TaskId,
        moving: bool,
    },
    /// base within `m` of the stage's base-position target (the end value of its track)
    BaseError {
        m: f64,
        task: TaskId,
    },
    /// every track of the stage has reached its end value
    TrackDone,
    /// a world joint (e.g. the door hinge) above / below a value
    WorldJointAbove {
        joint: String,
        value: f64,
    },
    WorldJointBelow {
        joint: String,
        value: f64,
    },
    /// base (x, y) within `tolerance_m` of a point
    BaseNear {
        point: Vector2<f64>,
        tolerance_m: f64,
    },
    /// base past the line through `point` with normal `normal`: (base - point) . normal > 0
    BaseBeyond {
        point: Vector2<f64>,
        normal: Vector2<f64>,
    },
    /// the gripper holds an object
    Grasped,
    /// the gripper holds nothing and its fingers have finished opening
    Released,
    /// the fingers have finished opening (`Open`) or closing (`Closed`, on an object or not)
    Gripper(wbmpc_core::GripperState),
    /// two bodies touch (either order)
    Contact(String, String),
    /// at least this many seconds into the stage
    Elapsed(f64),
    All(Vec<Condition>),
    Any(Vec<Condition>),
    Not(Box<Condition>),
}

impl Condition {
    /// A short description for reports: `door/hinge > 1.2`.
    pub fn describe(&self) -> String {
        match self {
            Condition::EeError {
                position_m,
                rotation_rad,
                moving,
                ..
            } => {
                let what = if *moving {
                    "ee tracking error"
                } else {
                    "ee error to the target"
                };
                if rotation_rad.is_finite() {
                    format!(
                        "{what} < {} m, {} rad",
                        short(*position_m),
                        short(*rotation_rad)
                    )
                } else {
                    format!("{what} < {} m", short(*position_m))
                }
            }
            Condition::BaseError { m, .. } => format!("base error to the target < {} m", short(*m)),
            Condition::TrackDone => "the stage's tracks are done".into(),
            Condition::WorldJointAbove { joint, value } => format!("{joint} > {}", short(*value)),
            Condition::WorldJointBelow { joint, value } => format!("{joint} < {}", short(*value)),
            Condition::BaseNear { point, tolerance_m } => {
                format!(
                    "base within {} m of ({}, {})",
                    short(*tolerance_m),
                    short(point.x),
                    short(point.y)
                )
            }
            Condition::BaseBeyond { point, normal } => {
                format!(
                    "base beyond ({}, {}) towards ({}, {})",
                    short(point.x),
                    short(point.y),
                    short(normal.x),
                    short(normal.y)
                )
            }
            Condition::Grasped => "grasped".into(),
            Condition::Released => "released".into(),
            Condition::Gripper(state) => format!("gripper {}", state.as_str()),
            Condition::Contact(a, b) => format!("contact {a} / {b}"),
            Condition::Elapsed(s) => format!("{} s elapsed", short(*s)),
            Condition::All(cs) => cs
                .iter()
                .map(|c| c.describe())
                .collect::<Vec<_>>()
                .join(" and "),
            Condition::Any(cs) => cs
                .iter()
                .map(|c| c.describe())
                .collect::<Vec<_>>()
                .join(" or "),
            Condition::Not(c) => format!("not ({})", c.describe()),
        }
    }
}

/// A number as a person reads it in a report: at most 4 decimals, no trailing zeros and no float
/// noise (`1.0471975511965976` -> `1.0472`, `23.999999999999996` -> `24`, `0.005` -> `0.005`).
pub fn short(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let r = format!("{v:.4}");
    let r = r.trim_end_matches('0').trim_end_matches('.');
    if r == "-0" {
        "0".into()
    } else {
        r.into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn track_walks_its_segments_and_holds_the_end() {
        let track = Track {
            start: None,
            segments: vec![
                Segment {
                    duration: 2.0,
                    kind: SegmentKind::LineTo(Vector2::new(2.0, 0.0)),
                },
                Segment {
                    duration: 1.0,
                    kind: SegmentKind::Wait,
                },
                Segment {
                    duration: 1.0,
                    kind: SegmentKind::LineBy(Vector3::new(0.0, 1.0, 0.0)),
                },
            ],
        };
        let m = Vector2::new(0.0, 0.0);
        assert_eq!(track.at(-1.0, &m), m);
        assert!((track.at(1.0, &m) - Vector2::new(1.0, 0.0)).norm() < 1e-12);
        assert!((track.at(2.5, &m) - Vector2::new(2.0, 0.0)).norm() < 1e-12);
        assert!((track.at(3.5, &m) - Vector2::new(2.0, 0.5)).norm() < 1e-12);
        assert!((track.at(10.0, &m) - Vector2::new(2.0, 1.0)).norm() < 1e-12);
        assert_eq!(track.duration(), 4.0);
    }

    #[test]
    fn arc_rotates_position_and_orientation_about_the_hinge() {
        let hinge = Vector3::new(1.0, 0.0, 0.0);
        let start = Isometry3::translation(1.0, 1.0, 0.9);
        let track = Track {
            start: Some(start),
            segments: vec![Segment {
                duration: 1.0,
                kind: SegmentKind::Arc {
                    point: hinge,
                    axis: Vector3::z_axis(),
                    angle: std::f64::consts::FRAC_PI_2,
                },
            }],
        };
        let end = track.at(1.0, &Isometry3::identity());
        assert!((end.translation.vector - Vector3::new(0.0, 0.0, 0.9)).norm() < 1e-12);
        assert!((end.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let half = track.at(0.5, &Isometry3::identity());
        // stays on the circle of radius 1 about the hinge
        assert!(((half.translation.vector - hinge).xy().norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn weight_ramp_is_linear_then_constant() {
        let w = WeightSchedule {
            value: 100.0,
            from: 0.0,
            ramp_s: 2.0,
        };
        assert_eq!(w.at(-1.0), 0.0);
        assert_eq!(w.at(1.0), 50.0);
        assert_eq!(w.at(5.0), 100.0);
        assert_eq!(WeightSchedule::constant(3.0).at(0.0), 3.0);
    }
}
