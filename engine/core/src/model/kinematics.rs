//! Forward kinematics of every frame, the geometric Jacobian of the end effector (and of any point on a
//! link) with respect to the whole-body state, and the arm's translational manipulability with its gradient.
//! Frames: `base_from_*` in the base frame, `world_from_*` in the world. Nothing here allocates once a
//! `KinematicsData` exists.
use super::robot::{FrameId, RobotModel};
use super::urdf::JointKind;
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// Buffers for kinematics calls, owned by the caller (one per thread).
#[derive(Clone, Debug)]
pub struct KinematicsData {
    /// base_from_link for every link, valid after `forward_kinematics`
    pub base_from_link: Vec<Isometry3<f64>>,
    /// translational Jacobian of the EE w.r.t. the arm joints, base frame (3 x n)
    jt: DMatrix<f64>,
    /// d jt / d q_k for each k (n matrices of 3 x n)
    djt: Vec<DMatrix<f64>>,
}

impl KinematicsData {
    pub fn new(model: &RobotModel) -> Self {
        let n = model.n_arm();
        KinematicsData {
            base_from_link: vec![Isometry3::identity(); model.n_frames()],
            jt: DMatrix::zeros(3, n),
            djt: vec![DMatrix::zeros(3, n); n],
        }
    }
}

/// world_from_base for base pose (x, y, theta): the base frame sits on the floor.
pub fn world_from_base(x: f64, y: f64, theta: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    )
}

impl RobotModel {
    /// base_from_link of every link for arm joint positions `q` (other movable joints at zero).
    pub fn forward_kinematics(&self, q: &[f64], data: &mut KinematicsData) {
        debug_assert_eq!(q.len(), self.n_arm());
        data.base_from_link[0] = Isometry3::identity();
        for li in 1..self.tree.links.len() {
            let ji = self.tree.links[li]
                .parent_joint
                .expect("non-root link has a parent");
            let j = &self.tree.joints[ji];
            let pos = self.joint_arm_index[ji].map_or(0.0, |a| q[a]);
            let motion = match j.kind {
                JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&j.axis, pos),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(j.axis.into_inner() * pos),
                    UnitQuaternion::identity(),
                ),
                JointKind::Fixed => Isometry3::identity(),
            };
            data.base_from_link[li] = data.base_from_link[j.parent_link] * j.origin * motion;
        }
    }

    /// world_from_frame for whole-body state `x` (allocates its own buffers; for tools and tests).
    pub fn world_from_frame(&self, x: &[f64], frame: FrameId) -> Isometry3<f64> {
        let mut data = KinematicsData::new(self);
        self.forward_kinematics(&x[3..], &mut data);
        world_from_base(x[0], x[1], x[2]) * data.base_from_link[frame.0]
    }

    /// world_from_ee (the EE link with its fixed offset) for whole-body state `x`.
    pub fn world_from_ee(&self, x: &[f64]) -> Isometry3<f64> {
        self.world_from_frame(x, self.ee_link) * self.link_from_ee
    }

    /// World pose of the EE and its geometric Jacobian `jac` (6 x nx: rows linear then angular velocity,
    /// world frame; columns x, y, theta, q_1..n). Leaves forward kinematics in `data`.
    pub fn ee_jacobian(
        &self,
        x: &[f64],
        data: &mut KinematicsData,
        jac: &mut DMatrix<f64>,
    ) -> Isometry3<f64> {
        self.forward_kinematics(&x[3..], data);
        let base_from_ee = data.base_from_link[self.ee_link.0] * self.link_from_ee;
        self.point_jacobian_with_fk(x, self.ee_link, &base_from_ee.translation.vector, data, jac);
        world_from_base(x[0], x[1], x[2]) * base_from_ee
    }

    /// Jacobian (6 x nx, world frame) of a point fixed to `frame`, given in the base frame as `base_p`,
    /// using the forward kinematics already in `data`. The angular rows are those of the frame.
    pub fn point_jacobian_with_fk(
        &self,
        x: &[f64],
        frame: FrameId,
        base_p: &Vector3<f64>,
        data: &KinematicsData,
        jac: &mut DMatrix<f64>,
    ) {
        let nx = self.nx();
        assert_eq!(jac.shape(), (6, nx), "jacobian buffer must be 6 x nx");
        jac.fill(0.0);
        let (c, s) = (x[2].cos(), x[2].sin());
        let world_r_base = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
        // base translation
        jac[(0, 0)] = 1.0;
        jac[(1, 1)] = 1.0;
        // base rotation about world z through the base origin: v = z x (p - p_base)
        let p_rel = world_r_base * base_p;
        jac[(0, 2)] = -p_rel.y;
        jac[(1, 2)] = p_rel.x;
        jac[(5, 2)] = 1.0;
        for &(a, child) in &self.link_arm_ancestors[frame.0] {
            let ji = self.tree.links[child].parent_joint.expect("joint");
            let j = &self.tree.joints[ji];
            let base_from_joint = &data.base_from_link[child];
            let axis = world_r_base * (base_from_joint.rotation * j.axis.into_inner());
            let col = 3 + a;
            match j.kind {
                JointKind::Prismatic => {
                    jac.fixed_view_mut::<3, 1>(0, col).copy_from(&axis);
                }
                _ => {
                    let r = world_r_base * (base_p - base_from_joint.translation.vector);
                    jac.fixed_view_mut::<3, 1>(0, col)
                        .copy_from(&axis.cross(&r));
                    jac.fixed_view_mut::<3, 1>(3, col).copy_from(&axis);
                }
            }
        }
    }

    /// Translational manipulability of the arm, m(q) = sqrt(det(Jt Jt^T) + eps) (eps = 0 for the plain
    /// measure), with Jt the 3 x n translational Jacobian of the EE w.r.t. the arm joints.
    pub fn manipulability(&self, q: &[f64], eps: f64, data: &mut KinematicsData) -> f64 {
        self.forward_kinematics(q, data);
        self.fill_arm_jacobian(data);
        let m = &data.jt * data.jt.transpose();
        (m.determinant() + eps).max(0.0).sqrt()
    }

    /// m(q) and its gradient d m / d q (length n), via the analytic derivative of the Jacobian:
    /// d det(M) / d q_k = 2 det(M) tr(Jt^T M^-1 dJt/dq_k).
    pub fn manipulability_gradient(
        &self,
        q: &[f64],
        eps: f64,
        data: &mut KinematicsData,
        grad: &mut DVector<f64>,
    ) -> f64 {
        let n = self.n_arm();
        self.forward_kinematics(q, data);
        self.fill_arm_jacobian(data);
        let mut mm = Matrix3::zeros();
        for i in 0..3 {
            for k in 0..3 {
                mm[(i, k)] = data.jt.row(i).dot(&data.jt.row(k));
            }
        }
        let det = mm.determinant();
        let m = (det + eps).max(0.0).sqrt();
        grad.fill(0.0);
        if m <= 0.0 {
            return 0.0;
        }
        // adj(M) = det(M) M^-1 stays finite at singular M: d det / dq = tr(adj(M) dM)
        let adj = adjugate3(&mm);
        self.fill_arm_jacobian_derivatives(data);
        for k in 0..n {
            // dM = dJ J^T + J dJ^T ; tr(adj dM) = 2 tr(adj dJ J^T) (adj symmetric)
            let mut tr = 0.0;
            for i in 0..3 {
                for l in 0..3 {
                    let mut djjt = 0.0;
                    for c in 0..n {
                        djjt += data.djt[k][(l, c)] * data.jt[(i, c)];
                    }
                    tr += adj[(i, l)] * djjt;
                }
            }
            grad[k] = tr / m; // d sqrt(det + eps) = d det / (2 m), and d det = 2 tr(...)
        }
        m
    }

    /// Jt (3 x n, base frame) of the EE from the forward kinematics in `data`.
    fn fill_arm_jacobian(&self, data: &mut KinematicsData) {
        let p = (data.base_from_link[self.ee_link.0] * self.link_from_ee)
            .translation
            .vector;
        data.jt.fill(0.0);
        for &(a, child) in &self.link_arm_ancestors[self.ee_link.0] {
            let (axis, origin, kind) = self.joint_axis_origin(child, data);
            let col = if kind == JointKind::Prismatic {
                axis
            } else {
                axis.cross(&(p - origin))
            };
            data.jt.fixed_view_mut::<3, 1>(0, a).copy_from(&col);
        }
    }

    /// d Jt / d q_k for every k (revolute chains; prismatic joints contribute no rotation).
    fn fill_arm_jacobian_derivatives(&self, data: &mut KinematicsData) {
        let p = (data.base_from_link[self.ee_link.0] * self.link_from_ee)
            .translation
            .vector;
        let chain = &self.link_arm_ancestors[self.ee_link.0];
        for m in data.djt.iter_mut() {
            m.fill(0.0);
        }
        for (ik, &(k, child_k)) in chain.iter().enumerate() {
            let (ak, ok, kind_k) = self.joint_axis_origin(child_k, data);
            if kind_k == JointKind::Prismatic {
                continue; // a prismatic joint translates everything after it: no change of the Jacobian
            }
            let dp = ak.cross(&(p - ok));
            for (ij, &(j, child_j)) in chain.iter().enumerate() {
                let (aj, oj, kind_j) = self.joint_axis_origin(child_j, data);
                let col = if ij > ik {
                    // joint k precedes j: a_j and o_j rotate about a_k
                    let daj = ak.cross(&aj);
                    if kind_j == JointKind::Prismatic {
                        daj
                    } else {
                        daj.cross(&(p - oj)) + aj.cross(&ak.cross(&(p - oj)))
                    }
                } else if kind_j == JointKind::Prismatic {
                    Vector3::zeros()
                } else {
                    aj.cross(&dp)
                };
                data.djt[k].fixed_view_mut::<3, 1>(0, j).copy_from(&col);
            }
        }
    }

    fn joint_axis_origin(
        &self,
        child: usize,
        data: &KinematicsData,
    ) -> (Vector3<f64>, Vector3<f64>, JointKind) {
        let ji = self.tree.links[child].parent_joint.expect("joint");
        let j = &self.tree.joints[ji];
        let t = &data.base_from_link[child];
        (
            t.rotation * j.axis.into_inner(),
            t.translation.vector,
            j.kind,
        )
    }
}

fn adjugate3(m: &Matrix3<f64>) -> Matrix3<f64> {
    let c = |r0: usize, r1: usize, c0: usize, c1: usize| {
        m[(r0, c0)] * m[(r1, c1)] - m[(r0, c1)] * m[(r1, c0)]
    };
    Matrix3::new(
        c(1, 2, 1, 2),
        -c(0, 2, 1, 2),
        c(0, 1, 1, 2),
        -c(1, 2, 0, 2),
        c(0, 2, 0, 2),
        -c(0, 1, 0, 2),
        c(1, 2, 0, 1),
        -c(0, 2, 0, 1),
        c(0, 1, 0, 1),
    )
}
