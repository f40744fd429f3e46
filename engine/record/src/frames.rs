//! The transforms of a recording: fixed robot joints, the EE frame and the world's fixed frames once on
//! `/tf_static`; per tick on `/tf` the base in the world, every movable robot joint and the world's
//! joints (the door hinge); the robot's joint states (`foxglove.JointStates`). Frame names are the
//! URDF's link names, `ee`, `ee_reference`, and the world's frame names (`door/frame`, `door/hinge`).
use crate::convert::{timestamp, transform};
use foxglove::messages::{FrameTransform, FrameTransforms, JointState, JointStates};
use nalgebra::Isometry3;
use std::sync::Arc;
use wbmpc_core::model::{world_from_base, KinematicsData, RobotModel};
use wbmpc_core::world::{World, WorldJoints, DOOR_HINGE};
use wbmpc_runtime::TickRecord;

/// The world's fixed frame, the parent of everything.
pub const WORLD_FRAME: &str = "world";
/// The EE frame (a fixed offset from the EE link).
pub const EE_FRAME: &str = "ee";
pub const EE_REFERENCE_FRAME: &str = "ee_reference";
/// The door's fixed frame and the frame that turns with the hinge (the leaf's parent).
pub const DOOR_FRAME: &str = "door/frame";

/// Forward kinematics of one robot in one world, with the names resolved once.
pub struct Frames {
    model: Arc<RobotModel>,
    kin: KinematicsData,
    /// link names, by link index
    links: Vec<String>,
    /// for every link but the root: (parent link, child link, joint index) of its joint
    movable: Vec<(usize, usize)>,
    fixed: Vec<(usize, usize)>,
    world: World,
    joints: WorldJoints,
    /// the arm's and wheels' joint names as in the URDF
    arm_joints: Vec<String>,
    wheel_joints: Vec<String>,
}

impl Frames {
    pub fn new(model: Arc<RobotModel>, world: &World) -> Frames {
        let tree = model.tree();
        let links: Vec<String> = tree.links.iter().map(|l| l.name.clone()).collect();
        let (mut movable, mut fixed) = (Vec::new(), Vec::new());
        for (li, l) in tree.links.iter().enumerate() {
            if let Some(j) = l.parent_joint {
                let pair = (tree.joints[j].parent_link, li);
                if tree.joints[j].kind.is_movable() {
                    movable.push(pair);
                } else {
                    fixed.push(pair);
                }
            }
        }
        Frames {
            kin: KinematicsData::new(&model),
            arm_joints: model.arm_joints().iter().map(|j| j.name.clone()).collect(),
            wheel_joints: model.wheel_joints().to_vec(),
            model,
            links,
            movable,
            fixed,
            world: world.clone(),
            joints: world.initial_joints(),
        }
    }

    /// What never moves: the robot's fixed joints, the EE frame on its link, and the world's fixed
    /// frames (the door frame) in the world.
    pub fn static_transforms(&mut self) -> FrameTransforms {
        let q0 = vec![0.0; self.model.n_arm()];
        self.model.forward_kinematics(&q0, &mut self.kin);
        let mut out: Vec<FrameTransform> = self
            .fixed
            .iter()
            .map(|&(p, c)| self.joint_transform(0.0, p, c))
            .collect();
        let ee_link = &self.links[self.model.ee_frame().0];
        out.push(transform(0.0, ee_link, EE_FRAME, self.model.link_from_ee()));
        if let Some(f) = self.world.frame(DOOR_FRAME, &self.joints) {
            out.push(transform(0.0, WORLD_FRAME, DOOR_FRAME, &f));
        }
        FrameTransforms { transforms: out }
    }

    fn joint_transform(&self, t: f64, parent: usize, child: usize) -> FrameTransform {
        let parent_from_child =
            self.kin.base_from_link[parent].inverse() * self.kin.base_from_link[child];
        transform(
            t,
            &self.links[parent],
            &self.links[child],
            &parent_from_child,
        )
    }

    /// One tick's moving frames: world -> base, every movable joint, the world's joints (the door's
    /// hinge frame in the door frame) and the EE reference (a translation in the world).
    pub fn transforms(&mut self, s: &TickRecord) -> FrameTransforms {
        let mut out = Vec::with_capacity(self.movable.len() + 3);
        if s.x.len() == self.model.nx() {
            self.model.forward_kinematics(&s.x[3..], &mut self.kin);
            let root = world_from_base(s.x[0], s.x[1], s.x[2]);
            out.push(transform(s.t, WORLD_FRAME, &self.links[0], &root));
            for &(p, c) in &self.movable {
                out.push(self.joint_transform(s.t, p, c));
            }
        }
        self.joints.update_from(&s.world_joints);
        if let (Some(frame), Some(hinge)) = (
            self.world.frame(DOOR_FRAME, &self.joints),
            self.world.frame(DOOR_HINGE, &self.joints),
        ) {
            out.push(transform(
                s.t,
                DOOR_FRAME,
                DOOR_HINGE,
                &(frame.inverse() * hinge),
            ));
        }
        if let Some(r) = &s.ee_reference {
            let iso = Isometry3::translation(r[0], r[1], r[2]);
            out.push(transform(s.t, WORLD_FRAME, EE_REFERENCE_FRAME, &iso));
        }
        FrameTransforms { transforms: out }
    }

    /// The EE positions (world frame) of the predicted states x_0..x_N (flattened, `nx` each).
    pub fn predicted_ee(&mut self, predicted_x: &[f64]) -> Vec<[f64; 3]> {
        let nx = self.model.nx();
        if nx == 0 {
            return Vec::new();
        }
        predicted_x
            .chunks_exact(nx)
            .map(|x| {
                self.model.forward_kinematics(&x[3..], &mut self.kin);
                let p = world_from_base(x[0], x[1], x[2])
                    * self.kin.base_from_link[self.model.ee_frame().0]
                    * self.model.link_from_ee()
                    * nalgebra::Point3::origin();
                [p.x, p.y, p.z]
            })
            .collect()
    }

    /// The joint states of the tick: arm joints (position, and velocity from the command), the wheels
    /// of a differential drive (velocity, the command's wheel speed), the world's joints (position).
    pub fn joint_states(&self, s: &TickRecord) -> JointStates {
        let n_arm = self.arm_joints.len();
        let arm_u = s.u.len().checked_sub(n_arm);
        let mut joints: Vec<JointState> = self
            .arm_joints
            .iter()
            .enumerate()
            .map(|(i, name)| JointState {
                name: name.clone(),
                position: s.x.get(3 + i).copied(),
                velocity: arm_u.and_then(|o| s.u.get(o + i)).copied(),
                ..Default::default()
            })
            .collect();
        if arm_u == Some(self.wheel_joints.len()) {
            joints.extend(
                self.wheel_joints
                    .iter()
                    .zip(&s.u)
                    .map(|(name, w)| JointState {
                        name: name.clone(),
                        velocity: Some(*w),
                        ..Default::default()
                    }),
            );
        }
        joints.extend(s.world_joints.iter().map(|(name, a)| JointState {
            name: name.clone(),
            position: Some(*a),
            ..Default::default()
        }));
        JointStates {
            timestamp: Some(timestamp(s.t)),
            joints,
        }
    }
}
