//! Door runs: the door's success criteria (base through, door closed afterwards, no unintended contact,
//! no joint limit violated, within the time limit), judged from the run's tick records, with a coarse
//! timeline for plots.
use crate::tick_record::TickRecord;
use serde::Serialize;
use wbmpc_core::model::RobotModel;
use wbmpc_core::world::{Door, World};

/// The base must clear the wall's far face by this much to count as through, m.
pub const FAR_SIDE_MARGIN_M: f64 = 0.05;
/// The door counts as closed below this hinge angle, rad.
pub const CLOSED_ANGLE_RAD: f64 = 0.05;
/// Door runs must end within this much sim time, s.
pub const TIME_LIMIT_S: f64 = 60.0;
/// One timeline entry every this many seconds.
const TIMELINE_EVERY_S: f64 = 0.25;

/// A contact (robot link, other body) seen during a stage: first and last time and how many ticks.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ContactSpan {
    pub robot_link: String,
    pub other: String,
    pub stage: String,
    pub first_s: f64,
    pub last_s: f64,
    pub ticks: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct DoorSample {
    pub t: f64,
    pub stage: String,
    /// base x, y, theta
    pub base: [f64; 3],
    pub door_angle_rad: f64,
    pub grasped: bool,
}

/// `metrics.json` key `door` of runs in a world with a door.
#[derive(Clone, Debug, Serialize)]
pub struct DoorMetrics {
    /// every criterion below holds
    pub success: bool,
    /// the whole base footprint (its collision circles) ended beyond the wall's far face + margin
    pub far_side: bool,
    /// signed distance of the base footprint's nearest point past the wall's far face at the end, m
    pub base_beyond_wall_m: f64,
    /// the door angle at the end is below `closed_angle_rad`
    pub closed_after: bool,
    pub closed_angle_rad: f64,
    pub door_angle_final_rad: f64,
    pub door_angle_max_rad: f64,
    /// the door was opened past 1 rad at some time, then closed (not just never opened)
    pub opened_then_closed: bool,
    /// contacts that are not the point of the behaviour: a robot link other than the gripper touching anything,
    /// the gripper touching anything but the door, any link touching the wall; the base touching the leaf only
    /// counts as intended in stages that ignore the leaf in their collision constraints
    pub unintended_contacts: Vec<ContactSpan>,
    pub intended_contacts: Vec<ContactSpan>,
    pub joint_limits_ok: bool,
    pub within_time: bool,
    pub time_limit_s: f64,
    /// the behaviour itself finished (all stages ran)
    pub behaviour_finished: bool,
    pub timeline: Vec<DoorSample>,
}

/// Collects what a door run needs, tick by tick.
pub struct DoorTracker {
    door: Door,
    gripper_links: Vec<String>,
    /// the base and what rides on it below the arm (wheels, casters)
    base_links: Vec<String>,
    /// the base's collision shapes' end points in the base frame (x, y) and radius (a sphere's
    /// centre twice)
    base_shapes: Vec<[f64; 5]>,
    unintended: Vec<ContactSpan>,
    intended: Vec<ContactSpan>,
    /// self contacts the robot allows (pairs self-collision does not check), by link names
    self_allowed: crate::contacts::SelfAllowed,
    timeline: Vec<DoorSample>,
    next_sample_s: f64,
    angle_max: f64,
    last_angle: f64,
    last_x: [f64; 3],
}

fn add(spans: &mut Vec<ContactSpan>, link: &str, other: &str, stage: &str, t: f64) {
    if let Some(s) = spans
        .iter_mut()
        .find(|s| s.robot_link == link && s.other == other && s.stage == stage)
    {
        s.last_s = t;
        s.ticks += 1;
    } else {
        spans.push(ContactSpan {
            robot_link: link.into(),
            other: other.into(),
            stage: stage.into(),
            first_s: t,
            last_s: t,
            ticks: 1,
        });
    }
}

impl DoorTracker {
    /// None when the world has no door.
    pub fn new(model: &RobotModel, world: &World) -> Option<Self> {
        let door = world.door.clone()?;
        let base_link = model.base_link().to_string();
        let base_shapes = model
            .collision()
            .shapes
            .iter()
            .filter(|c| c.link_name == base_link)
            .map(|c| {
                let (a, b) = c.segment();
                [a.x, a.y, b.x, b.y, c.radius]
            })
            .collect();
        Some(DoorTracker {
            door,
            gripper_links: model.gripper_links(),
            base_links: model.base_links(),
            base_shapes,
            unintended: Vec::new(),
            intended: Vec::new(),
            self_allowed: crate::contacts::SelfAllowed::of(model),
            timeline: Vec::new(),
            next_sample_s: 0.0,
            angle_max: f64::NEG_INFINITY,
            last_angle: f64::NAN,
            last_x: [f64::NAN; 3],
        })
    }

    /// Is this contact the point of the behaviour in a stage whose collision constraints ignore `ignored`?
    fn intended(&self, link: &str, other: &str, ignored: &[String]) -> bool {
        if other == "door/wall" || other == "door/frame" {
            return false;
        }
        if let Some(own) = other.strip_prefix("robot/") {
            return self.self_allowed.allows(link, own);
        }
        let on_door = other == "door/leaf" || other == "door/handle";
        if self.gripper_links.iter().any(|g| g == link) {
            return on_door;
        }
        self.base_links.iter().any(|b| b == link)
            && other == "door/leaf"
            && ignored.iter().any(|n| n == "door/leaf")
    }

    /// Take one tick's record into account.
    pub fn observe(&mut self, r: &TickRecord) {
        let (t, stage, x, world_joints, grasped) =
            (r.t, r.stage.as_str(), &r.x, &r.world_joints, r.grasped);
        let ignored = &r.allowed_contacts;
        let angle = world_joints
            .iter()
            .find(|(n, _)| n == wbmpc_core::world::DOOR_HINGE)
            .map_or(f64::NAN, |(_, a)| *a);
        self.angle_max = self.angle_max.max(angle);
        self.last_angle = angle;
        self.last_x = [x[0], x[1], x[2]];
        for c in &r.contacts {
            let (link, other) = (c.robot_link.as_str(), c.other.as_str());
            if self.intended(link, other, ignored) {
                add(&mut self.intended, link, other, stage, t);
            } else {
                add(&mut self.unintended, link, other, stage, t);
            }
        }
        if t + 1e-9 >= self.next_sample_s {
            self.next_sample_s += TIMELINE_EVERY_S;
            self.timeline.push(DoorSample {
                t,
                stage: stage.to_string(),
                base: self.last_x,
                door_angle_rad: angle,
                grasped,
            });
        }
    }

    /// Signed distance of the base footprint past the wall's far face for base pose `x` (m; > 0 = through).
    pub fn base_beyond_wall(&self, x: [f64; 3]) -> f64 {
        let frame = self.door.world_from_frame();
        // the wall lies on the non-swing side of the hinge-axis plane: that side's normal is the way through
        let n = frame.rotation * nalgebra::Vector3::y() * (-self.door.opens.sign());
        let o = frame.translation.vector;
        let (s, c) = x[2].sin_cos();
        let beyond = |ox: f64, oy: f64, r: f64| {
            let px = x[0] + c * ox - s * oy - o.x;
            let py = x[1] + s * ox + c * oy - o.y;
            px * n.x + py * n.y - r - self.door.wall_thickness_m
        };
        self.base_shapes
            .iter()
            .map(|&[ax, ay, bx, by, r]| beyond(ax, ay, r).min(beyond(bx, by, r)))
            .fold(f64::INFINITY, f64::min)
    }

    pub fn finish(
        self,
        duration_s: f64,
        joint_limit_violation_max: f64,
        behaviour_finished: bool,
    ) -> DoorMetrics {
        let beyond = self.base_beyond_wall(self.last_x);
        let far_side = beyond > FAR_SIDE_MARGIN_M;
        let closed_after = self.last_angle.abs() < CLOSED_ANGLE_RAD;
        let opened_then_closed = self.angle_max > 1.0 && closed_after;
        let joint_limits_ok = joint_limit_violation_max <= 1e-3;
        let within_time = duration_s <= TIME_LIMIT_S + 1e-9;
        DoorMetrics {
            success: far_side
                && closed_after
                && opened_then_closed
                && self.unintended.is_empty()
                && joint_limits_ok
                && within_time
                && behaviour_finished,
            far_side,
            base_beyond_wall_m: beyond,
            closed_after,
            closed_angle_rad: CLOSED_ANGLE_RAD,
            door_angle_final_rad: self.last_angle,
            door_angle_max_rad: self.angle_max,
            opened_then_closed,
            unintended_contacts: self.unintended,
            intended_contacts: self.intended,
            joint_limits_ok,
            within_time,
            time_limit_s: TIME_LIMIT_S,
            behaviour_finished,
            timeline: self.timeline,
        }
    }
}
