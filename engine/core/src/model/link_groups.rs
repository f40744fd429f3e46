//! The robot's link groups whose contact can be the point of a task: the base (the links no arm joint
//! moves: chassis, wheels, casters) and the gripper (the hand, the link the finger joints hang from, and
//! everything below it; without a gripper, the EE link and below). A stage's `allow_contact` lets these
//! touch the objects it names; the arm's other links keep their collision constraints.
use super::RobotModel;

impl RobotModel {
    /// Whether no arm joint moves link `link` (an index of `tree().links`).
    pub fn is_base_link(&self, link: usize) -> bool {
        self.link_arm_ancestors
            .get(link)
            .is_some_and(|a| a.is_empty())
    }

    /// Whether link `link` is the gripper's hand or hangs from it.
    pub fn is_gripper_link(&self, link: usize) -> bool {
        let tree = self.tree();
        let hand = self
            .gripper()
            .and_then(|g| g.joints.first())
            .and_then(|j| tree.joint_index(j))
            .map(|j| tree.joints[j].parent_link)
            .or_else(|| tree.link_index(self.ee_link()));
        let Some(top) = hand else {
            return false;
        };
        let mut cur = link;
        loop {
            if cur == top {
                return true;
            }
            match tree.links.get(cur).and_then(|l| l.parent_joint) {
                Some(j) => cur = tree.joints[j].parent_link,
                None => return false,
            }
        }
    }

    /// The names of the base's links, in the URDF's order.
    pub fn base_links(&self) -> Vec<String> {
        self.link_names_where(|i| self.is_base_link(i))
    }

    /// The names of the gripper's links, in the URDF's order.
    pub fn gripper_links(&self) -> Vec<String> {
        self.link_names_where(|i| self.is_gripper_link(i))
    }

    /// Whether link `link` may touch an object a stage's `allow_contact` names: a base or gripper link.
    pub fn may_touch_allowed(&self, link: usize) -> bool {
        self.is_base_link(link) || self.is_gripper_link(link)
    }

    fn link_names_where(&self, keep: impl Fn(usize) -> bool) -> Vec<String> {
        let tree = self.tree();
        (0..tree.links.len())
            .filter(|&i| keep(i))
            .map(|i| tree.links[i].name.clone())
            .collect()
    }
}
