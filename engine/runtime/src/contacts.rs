//! `ContactTracker`: the contact events of a run that no stage allows (`unintended_contacts` in
//! metrics.json). A contact the robot reports (its link against a world object, the floor or another of
//! its links) is allowed when the running stage's `allow_contact` names the object and the link is a base
//! or gripper link (the links it lets touch, `wbmpc_core::model` link groups), or, against the robot
//! itself, when the robot file never checks that pair (links without collision shapes, links joined by one
//! joint or fixed together, `collision.allowed_pairs`); and the gripper's links touch what they hold while a grasp is on. An event
//! is one (link, other) pair in contact over consecutive ticks.
use crate::door::ContactSpan;
use crate::tick_record::TickRecord;
use serde::Serialize;
use wbmpc_core::model::RobotModel;

/// What metrics.json says about unintended contacts.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ContactSummary {
    /// contact events no stage allows
    pub events: usize,
    /// the same contacts grouped per (link, other, stage), with their first and last times
    pub spans: Vec<ContactSpan>,
}

/// Which robot links may touch each other: the pairs self-collision does not check.
#[derive(Clone, Debug)]
pub struct SelfAllowed {
    /// (link a, link b) names of the checked pairs, both orders
    checked: Vec<(String, String)>,
}

impl SelfAllowed {
    pub fn of(model: &RobotModel) -> Self {
        let names: Vec<&str> = model.tree().links.iter().map(|l| l.name.as_str()).collect();
        let mut checked = Vec::new();
        for a in &names {
            for b in &names {
                if model.checks_self_pair(a, b) {
                    checked.push((a.to_string(), b.to_string()));
                }
            }
        }
        SelfAllowed { checked }
    }
    pub fn allows(&self, a: &str, b: &str) -> bool {
        !self.checked.iter().any(|(x, y)| x == a && y == b)
    }
}

pub struct ContactTracker {
    self_allowed: SelfAllowed,
    /// the hand and what hangs from it: touching is the point of a grasp
    gripper_links: Vec<String>,
    /// the base and gripper links: the links a stage's `allow_contact` lets touch
    touch_links: Vec<String>,
    /// (link, other) pairs in unintended contact at the last tick
    touching: Vec<(String, String)>,
    now: Vec<(String, String)>,
    summary: ContactSummary,
}

impl ContactTracker {
    pub fn new(model: &RobotModel) -> Self {
        ContactTracker {
            self_allowed: SelfAllowed::of(model),
            gripper_links: model.gripper_links(),
            touch_links: model
                .base_links()
                .into_iter()
                .chain(model.gripper_links())
                .collect(),
            touching: Vec::new(),
            now: Vec::new(),
            summary: ContactSummary::default(),
        }
    }

    /// Is the contact of `link` with `other` allowed while `allowed` (the stage's `allow_contact`) holds
    /// and the gripper holds something (`grasped`)?
    pub fn allowed(&self, link: &str, other: &str, allowed: &[String], grasped: bool) -> bool {
        match other.strip_prefix("robot/") {
            Some(own) => self.self_allowed.allows(link, own),
            None => {
                (allowed.iter().any(|a| a == other) && self.touch_links.iter().any(|l| l == link))
                    || (grasped && other != "floor" && self.gripper_links.iter().any(|g| g == link))
            }
        }
    }

    /// Take one tick's record into account.
    pub fn observe(&mut self, r: &TickRecord) {
        self.now.clear();
        for c in &r.contacts {
            if self.allowed(&c.robot_link, &c.other, &r.allowed_contacts, r.grasped) {
                continue;
            }
            let key = (c.robot_link.clone(), c.other.clone());
            if self.now.contains(&key) {
                continue;
            }
            if !self.touching.contains(&key) {
                self.summary.events += 1;
            }
            match self
                .summary
                .spans
                .iter_mut()
                .find(|s| s.robot_link == key.0 && s.other == key.1 && s.stage == r.stage)
            {
                Some(s) => {
                    s.last_s = r.t;
                    s.ticks += 1;
                }
                None => self.summary.spans.push(ContactSpan {
                    robot_link: key.0.clone(),
                    other: key.1.clone(),
                    stage: r.stage.clone(),
                    first_s: r.t,
                    last_s: r.t,
                    ticks: 1,
                }),
            }
            self.now.push(key);
        }
        std::mem::swap(&mut self.touching, &mut self.now);
    }

    pub fn finish(self) -> ContactSummary {
        self.summary
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wbmpc_core::Contact;

    fn panda() -> RobotModel {
        let robots = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots");
        RobotModel::resolve("panda-diffdrive", &robots).expect("robot")
    }

    fn tick(t: f64, contacts: &[(&str, &str)], allowed: &[&str]) -> TickRecord {
        TickRecord {
            t,
            stage: "s".into(),
            contacts: contacts
                .iter()
                .map(|(l, o)| Contact {
                    robot_link: l.to_string(),
                    other: o.to_string(),
                    normal_force_n: 1.0,
                })
                .collect(),
            allowed_contacts: allowed.iter().map(|s| s.to_string()).collect(),
            ..TickRecord::default()
        }
    }

    #[test]
    fn events_count_what_no_stage_allows() {
        let mut c = ContactTracker::new(&panda());
        // a table touched for two ticks, let go, touched again: two events
        c.observe(&tick(0.0, &[("panda_hand", "table")], &[]));
        c.observe(&tick(0.01, &[("panda_hand", "table")], &[]));
        c.observe(&tick(0.02, &[], &[]));
        c.observe(&tick(0.03, &[("panda_hand", "table")], &[]));
        // allowed by the stage, or a self contact of neighbours: none
        c.observe(&tick(0.04, &[("panda_hand", "door/leaf")], &["door/leaf"]));
        c.observe(&tick(0.05, &[("panda_link7", "robot/panda_hand")], &[]));
        c.observe(&tick(0.055, &[("panda_link5", "robot/panda_link7")], &[]));
        // links without collision shapes (the fingers) are never checked: a gripper's own linkage
        // (xArm: finger against inner knuckle) touches by design
        c.observe(&tick(
            0.056,
            &[("panda_leftfinger", "robot/panda_link5")],
            &[],
        ));
        let mut held = tick(0.058, &[("panda_leftfinger", "door/handle")], &[]);
        held.grasped = true;
        c.observe(&held);
        // the forearm on the base: a checked self pair
        c.observe(&tick(0.06, &[("panda_link5", "robot/base_link")], &[]));
        // an arm link on an object the stage allows: only the base and the gripper may touch it
        c.observe(&tick(0.07, &[("panda_link4", "door/leaf")], &["door/leaf"]));
        let s = c.finish();
        assert_eq!(s.events, 4, "{s:?}");
        assert_eq!(s.spans.len(), 3);
        assert_eq!(s.spans[0].ticks, 3);
    }
}
