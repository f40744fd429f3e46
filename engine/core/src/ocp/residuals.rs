//! Task residuals e_i(x, u) and their exact Jacobians, the pieces of the Gauss-Newton cost
//! sum_i w_i ||e_i||^2_Q_i (paper eq. 6-7). Each is checked against finite differences in the tests.
use super::tasks::{OrientationError, TaskKind, TaskReference};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Vector3};

/// What the residuals need from the kinematics at one knot.
pub struct KnotKinematics<'a> {
    pub x: &'a [f64],
    pub u: Option<&'a [f64]>,
    pub world_from_ee: &'a Isometry3<f64>,
    /// 6 x nx geometric Jacobian of the EE (linear rows, then angular), world frame
    pub ee_jacobian: &'a DMatrix<f64>,
    pub n_base_u: usize,
}

/// A residual and its Jacobians for one task at one knot; buffers sized once for the task.
#[derive(Clone, Debug)]
pub struct ResidualBlock {
    pub e: DVector<f64>,
    /// d e / d x (dim x nx)
    pub jx: DMatrix<f64>,
    /// d e / d u (dim x nu)
    pub ju: DMatrix<f64>,
}

impl ResidualBlock {
    pub fn new(dim: usize, nx: usize, nu: usize) -> Self {
        ResidualBlock {
            e: DVector::zeros(dim),
            jx: DMatrix::zeros(dim, nx),
            ju: DMatrix::zeros(dim, nu),
        }
    }
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut w = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w += two_pi;
    }
    w
}

/// The paper's orientation error 0.5 tr(I - Rref^T R) (eq. 7).
pub fn trace_error(r: &Matrix3<f64>, r_ref: &Matrix3<f64>) -> f64 {
    0.5 * (3.0 - (r_ref.transpose() * r).trace())
}

/// Inverse of the left Jacobian of SO(3) at rotation vector `phi`.
fn left_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = phi.cross_matrix();
    let c = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() - 0.5 * k + c * k * k
}

/// Evaluate task `kind` against `reference` at one knot into `out` (e, d e/dx, d e/du).
pub fn evaluate(
    kind: &TaskKind,
    reference: &TaskReference,
    kin: &KnotKinematics,
    out: &mut ResidualBlock,
) {
    out.jx.fill(0.0);
    out.ju.fill(0.0);
    let nx = kin.x.len();
    // a base-relative reference turns with the base: d(ref)/d(x, y, theta) enters the Jacobian
    let on_base = matches!(reference, TaskReference::PoseInBase(_));
    let base_relative;
    let reference = match reference {
        TaskReference::PoseInBase(base_from_ref) => {
            base_relative = TaskReference::Pose(
                crate::model::world_from_base(kin.x[0], kin.x[1], kin.x[2]) * base_from_ref,
            );
            &base_relative
        }
        other => other,
    };
    match (kind, reference) {
        (TaskKind::EePose { .. } | TaskKind::EePosition, TaskReference::Pose(world_from_ref)) => {
            let p = kin.world_from_ee.translation.vector;
            let dp = p - world_from_ref.translation.vector;
            for i in 0..3 {
                out.e[i] = dp[i];
                for c in 0..nx {
                    out.jx[(i, c)] = kin.ee_jacobian[(i, c)];
                }
            }
            if on_base {
                // ref = b + R(theta) r: d/dx = e_x, d/dy = e_y, d/dtheta = z x (ref - b)
                let arm = world_from_ref.translation.vector - Vector3::new(kin.x[0], kin.x[1], 0.0);
                out.jx[(0, 0)] -= 1.0;
                out.jx[(1, 1)] -= 1.0;
                out.jx[(0, 2)] += arm.y;
                out.jx[(1, 2)] -= arm.x;
            }
            let r = kin.world_from_ee.rotation.to_rotation_matrix().into_inner();
            let r_ref = world_from_ref.rotation.to_rotation_matrix().into_inner();
            match kind {
                TaskKind::EePose {
                    orientation: OrientationError::Trace,
                } => {
                    out.e[3] = trace_error(&r, &r_ref);
                    // d e = -0.5 w . a, a = vee-like of M = R Rref^T (see tests)
                    let m = r * r_ref.transpose();
                    let a = Vector3::new(
                        m[(1, 2)] - m[(2, 1)],
                        m[(2, 0)] - m[(0, 2)],
                        m[(0, 1)] - m[(1, 0)],
                    );
                    for c in 0..nx {
                        let w = Vector3::new(
                            kin.ee_jacobian[(3, c)],
                            kin.ee_jacobian[(4, c)],
                            kin.ee_jacobian[(5, c)],
                        );
                        out.jx[(3, c)] = -0.5 * w.dot(&a);
                    }
                    if on_base {
                        // the reference turns at z theta_dot: d e = -0.5 (w - M z theta_dot) . a,
                        // and M z . a = z . a (a is M's axis)
                        out.jx[(3, 2)] += 0.5 * a.z;
                    }
                }
                TaskKind::EePose {
                    orientation: OrientationError::RotationVector,
                } => {
                    // e = log(R Rref^T) (world frame); d e = Jl^-1(e) w
                    // via quaternions: the matrix route (acos of the trace) turns NaN when rounding
                    // pushes the trace of a near-identity product past 3
                    let phi = (kin.world_from_ee.rotation * world_from_ref.rotation.inverse())
                        .scaled_axis();
                    let jinv = left_jacobian_inverse(&phi);
                    for i in 0..3 {
                        out.e[3 + i] = phi[i];
                    }
                    for c in 0..nx {
                        let w = Vector3::new(
                            kin.ee_jacobian[(3, c)],
                            kin.ee_jacobian[(4, c)],
                            kin.ee_jacobian[(5, c)],
                        );
                        let d = jinv * w;
                        for i in 0..3 {
                            out.jx[(3 + i, c)] = d[i];
                        }
                    }
                    if on_base {
                        // d(R Rref^T) = ([w] - [M z theta_dot]) M with M = R Rref^T
                        let m = kin.world_from_ee.rotation * world_from_ref.rotation.inverse();
                        let d = jinv * (m * Vector3::z());
                        for i in 0..3 {
                            out.jx[(3 + i, 2)] -= d[i];
                        }
                    }
                }
                _ => {}
            }
        }
        (TaskKind::BasePosition, TaskReference::Position2(p_ref)) => {
            out.e[0] = kin.x[0] - p_ref.x;
            out.e[1] = kin.x[1] - p_ref.y;
            out.jx[(0, 0)] = 1.0;
            out.jx[(1, 1)] = 1.0;
        }
        (TaskKind::BaseHeading, TaskReference::Heading(h)) => {
            out.e[0] = wrap_angle(kin.x[2] - h);
            out.jx[(0, 2)] = 1.0;
        }
        (TaskKind::WheelVelocity, TaskReference::Velocity(v_ref)) => {
            match kin.u {
                Some(u) => {
                    for i in 0..kin.n_base_u {
                        out.e[i] = u[i] - v_ref[i];
                        out.ju[(i, i)] = 1.0;
                    }
                }
                None => out.e.fill(0.0), // terminal knot: no control
            }
        }
        (TaskKind::Posture, TaskReference::Posture(q_ref)) => {
            for i in 0..q_ref.len() {
                out.e[i] = kin.x[3 + i] - q_ref[i];
                out.jx[(i, 3 + i)] = 1.0;
            }
        }
        // a reference of the wrong kind is refused when the parameters are validated; keep e = 0 here
        _ => out.e.fill(0.0),
    }
}

/// Whether `reference` is the right kind (and size) for `kind`.
pub fn reference_matches(
    kind: &TaskKind,
    reference: &TaskReference,
    n_arm: usize,
    n_base_u: usize,
) -> bool {
    match (kind, reference) {
        (
            TaskKind::EePose { .. } | TaskKind::EePosition,
            TaskReference::Pose(p) | TaskReference::PoseInBase(p),
        ) => {
            p.translation.vector.iter().all(|v| v.is_finite())
                && p.rotation.coords.iter().all(|v| v.is_finite())
        }
        (TaskKind::BasePosition, TaskReference::Position2(p)) => p.iter().all(|v| v.is_finite()),
        (TaskKind::BaseHeading, TaskReference::Heading(h)) => h.is_finite(),
        (TaskKind::WheelVelocity, TaskReference::Velocity(v)) => {
            v.len() == n_base_u && v.iter().all(|x| x.is_finite())
        }
        (TaskKind::Posture, TaskReference::Posture(q)) => {
            q.len() == n_arm && q.iter().all(|x| x.is_finite())
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{KinematicsData, RobotModel};
    use nalgebra::{Rotation3, Translation3, UnitQuaternion, Vector2};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::path::Path;

    fn panda() -> RobotModel {
        RobotModel::resolve(
            "panda-diffdrive",
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots"),
        )
        .unwrap()
    }

    fn random_state(m: &RobotModel, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let mut x = vec![
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-3.0..3.0),
        ];
        x.extend(
            m.arm_joints()
                .iter()
                .map(|j| rng.gen_range(j.lower..j.upper)),
        );
        x
    }

    fn eval(
        m: &RobotModel,
        kind: &TaskKind,
        r: &TaskReference,
        x: &[f64],
        u: &[f64],
        out: &mut ResidualBlock,
    ) {
        let mut data = KinematicsData::new(m);
        let mut jac = DMatrix::zeros(6, m.nx());
        let pose = m.ee_jacobian(x, &mut data, &mut jac);
        let kin = KnotKinematics {
            x,
            u: Some(u),
            world_from_ee: &pose,
            ee_jacobian: &jac,
            n_base_u: m.base().n_controls(),
        };
        evaluate(kind, r, &kin, out);
    }

    /// every task residual's Jacobians (x and u) against central differences
    #[test]
    fn task_jacobians_match_finite_differences() {
        let m = panda();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (nx, nu, na, nb) = (m.nx(), m.nu(), m.n_arm(), m.base().n_controls());
        let h = 1e-6;
        for _ in 0..30 {
            let x = random_state(&m, &mut rng);
            let u: Vec<f64> = (0..nu).map(|_| rng.gen_range(-2.0..2.0)).collect();
            let target = Isometry3::from_parts(
                Translation3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(0.2..1.2),
                ),
                UnitQuaternion::from_euler_angles(
                    rng.gen_range(-3.0..3.0),
                    rng.gen_range(-1.5..1.5),
                    rng.gen_range(-3.0..3.0),
                ),
            );
            let cases = [
                (
                    TaskKind::EePose {
                        orientation: OrientationError::Trace,
                    },
                    TaskReference::Pose(target),
                ),
                (
                    TaskKind::EePose {
                        orientation: OrientationError::RotationVector,
                    },
                    TaskReference::Pose(target),
                ),
                (TaskKind::EePosition, TaskReference::Pose(target)),
                (
                    TaskKind::EePose {
                        orientation: OrientationError::Trace,
                    },
                    TaskReference::PoseInBase(target),
                ),
                (
                    TaskKind::EePose {
                        orientation: OrientationError::RotationVector,
                    },
                    TaskReference::PoseInBase(target),
                ),
                (TaskKind::EePosition, TaskReference::PoseInBase(target)),
                (
                    TaskKind::BasePosition,
                    TaskReference::Position2(Vector2::new(0.3, -0.2)),
                ),
                (TaskKind::BaseHeading, TaskReference::Heading(0.5)),
                (
                    TaskKind::WheelVelocity,
                    TaskReference::Velocity(DVector::from_element(nb, 0.1)),
                ),
                (
                    TaskKind::Posture,
                    TaskReference::Posture(DVector::from_element(na, -0.3)),
                ),
            ];
            for (kind, r) in &cases {
                let dim = kind.residual_dim(na, nb);
                let mut b0 = ResidualBlock::new(dim, nx, nu);
                let (mut bp, mut bm) = (b0.clone(), b0.clone());
                eval(&m, kind, r, &x, &u, &mut b0);
                for c in 0..nx {
                    let (mut xp, mut xm) = (x.clone(), x.clone());
                    xp[c] += h;
                    xm[c] -= h;
                    eval(&m, kind, r, &xp, &u, &mut bp);
                    eval(&m, kind, r, &xm, &u, &mut bm);
                    for i in 0..dim {
                        let fd = (bp.e[i] - bm.e[i]) / (2.0 * h);
                        assert!(
                            (b0.jx[(i, c)] - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                            "{kind:?}: de{i}/dx{c} = {} vs fd {fd}",
                            b0.jx[(i, c)]
                        );
                    }
                }
                for c in 0..nu {
                    let (mut up, mut um) = (u.clone(), u.clone());
                    up[c] += h;
                    um[c] -= h;
                    eval(&m, kind, r, &x, &up, &mut bp);
                    eval(&m, kind, r, &x, &um, &mut bm);
                    for i in 0..dim {
                        let fd = (bp.e[i] - bm.e[i]) / (2.0 * h);
                        assert!(
                            (b0.ju[(i, c)] - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                            "{kind:?}: de{i}/du{c} = {} vs fd {fd}",
                            b0.ju[(i, c)]
                        );
                    }
                }
            }
        }
    }

    /// regression: the rotation-vector error was NaN when the EE sat exactly on its reference
    #[test]
    fn rotation_vector_error_is_finite_at_the_target() {
        let m = panda();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let kind = TaskKind::EePose {
            orientation: OrientationError::RotationVector,
        };
        let mut b = ResidualBlock::new(6, m.nx(), m.nu());
        for _ in 0..500 {
            let mut x = random_state(&m, &mut rng);
            let at = m.world_from_ee(&x);
            for v in x.iter_mut() {
                *v += rng.gen_range(-1e-9..1e-9); // rounding-level distance from the reference
            }
            eval(
                &m,
                &kind,
                &TaskReference::Pose(at),
                &x,
                &vec![0.0; m.nu()],
                &mut b,
            );
            assert!(
                b.e.iter().chain(b.jx.iter()).all(|v| v.is_finite()),
                "{:?}",
                b.e
            );
            assert!(b.e.norm() < 1e-6);
        }
    }

    #[test]
    fn trace_error_is_zero_at_the_target_and_one_at_a_half_turn() {
        let r = Matrix3::identity();
        assert_eq!(trace_error(&r, &r), 0.0);
        let flip = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2)
            .into_inner();
        assert!((trace_error(&flip, &r) - 1.0).abs() < 1e-12);
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}
