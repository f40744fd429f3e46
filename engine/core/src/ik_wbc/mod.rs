//! The IK-based whole-body controller: the paper's baseline (IV.B), after Haviland et al. 2022, "A holistic
//! approach to reactive mobile manipulation". One QP per tick over the controls u (wheel speeds, joint
//! velocities) and one slack per collision row; no horizon, so it is myopic by design.
//!
//! The QP, with xdot = G(x) u the whole-body model (diff-drive: (v cos th, v sin th, omega) from the
//! wheels) and, for every task i active at knot 0, its residual e_i and Jacobian J_i from `ocp::residuals`:
//!
//! ```text
//! minimise  sum_i w_i ||J_i G u + k e_i||^2_Qi  +  ||u||^2_R  +  c_m d/dt(w_m / m(q))  -  k_eps theta_eps omega
//!           +  sum_c (rho s_c^2 + sigma s_c)
//! s.t.      -u_max <= u <= u_max
//!           qdot_j >= -xi (q_j - q_lo_j - rho_s) / (rho_i - rho_s)     when q_j - q_lo_j < rho_i   (same at q_hi)
//!           d_c_dot + s_c >= -xi_c (d_c - m - d_s) / (d_i - d_s)         when d_s <= d_c - m < d_i,  s_c >= 0
//!           d_c_dot + s_c >= 0                                         when 0 <= d_c - m < d_s
//!           d_c_dot + s_c >= -xi_c (d_c - m) / (d_i - d_s)               when d_c - m < 0
//! ```
//! (a pair that starts closer than d_s may stay where it is; only one inside the margin is pushed out)
//! with d_c the signed distance of a collision pair (robot shape against an obstacle or another robot
//! shape, `collision::CollisionRows`, at most `collision_rows` of the closest), m the robot's margin, and
//! d/dt(w_m / m) = -(w_m / m^2) grad m^T qdot: Haviland's manipulability gradient ascent, weighted
//! so that it is the rate of the MPC's own manipulability cost w_m / m (paper eq. 9); k_eps theta_eps omega
//! is Haviland's term turning the base toward the arm. A task on the controls themselves (the wheel-velocity task) is tracked directly: w ||e(x, u)||^2_Q.
//!
//! `settings` holds the gains and limits, `qp` the QP in Clarabel's standard form, `assembly` how each
//! tick fills it from the tasks and dampers, `controller` the controller itself (validation, the tick,
//! the shared hold-then-stop `FaultLadder`).
mod assembly;
mod controller;
mod qp;
mod settings;
#[cfg(test)]
mod tests;

pub use assembly::task_stiffening;
pub use controller::IkWbcController;
pub use settings::IkWbcSettings;
