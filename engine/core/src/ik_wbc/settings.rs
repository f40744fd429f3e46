//! `IkWbcSettings`: the baseline's gains and limits, fixed when it is built, and their validation.
use crate::collision::RobotGeometry;
use crate::model::RobotModel;
use crate::ocp::OcpError;

/// Gains and limits of the baseline, fixed when it is built, with the default of each field (tuned on
/// the paper's reach experiment: docs/tuning.md).
#[derive(Clone, Debug)]
pub struct IkWbcSettings {
    /// control period, s; default 0.01 (100 Hz, as the MPC)
    pub tick_s: f64,
    /// k: task error to desired task rate, 1/s; default 1.0 (a 1/e time of 1 s, EE speed ~0.5 m/s at 0.5 m)
    pub task_gain: f64,
    /// cap on the norm of each task's desired rate k e_i (residual units per s); default 0.8.
    /// Far from the target the rate saturates instead of asking for metres per second, as in Haviland's
    /// servoing, so that the least-squares compromise under the velocity bounds keeps its direction.
    pub task_rate_max: f64,
    /// c_m: scale of the manipulability term c_m d/dt(w_m / m), w_m the plan's manipulability weight at
    /// knot 0 (the MPC's weight on 1/m, 0 = off); default 1.0: the baseline descends the MPC's own
    /// manipulability cost at its instantaneous rate
    pub manipulability_gain: f64,
    /// e_s: below this residual norm a state task's weight is multiplied by e_s / |e| (Haviland's slack
    /// cost 1/e), up to task_stiffening_max; default 0.05 (0 = off)
    pub task_stiffening_error_m: f64,
    /// cap of that factor; default 100
    pub task_stiffening_max: f64,
    /// k_eps: Haviland's base-orientation term -k_eps theta_eps omega, theta_eps the bearing of the EE
    /// in the base frame: turns a non-holonomic base to face its arm while an EE task is active, so the
    /// myopic QP does not stall with the target beside the base; default 0.5 (0 = off)
    pub base_heading_gain: f64,
    /// epsilon inside the root of m(q) (as the OCP's); default 1e-6
    pub manipulability_eps: f64,
    /// diagonal of R, one entry per control (the MPC's defaults: 1e-3 base controls, 1e-2 joints)
    pub control_cost: Vec<f64>,
    /// rho_i: a joint damper is active within this distance of its (margin-shrunk) limit, rad; default 0.5
    pub joint_influence_rad: f64,
    /// rho_s: the damper stops the joint this far inside its margin-shrunk limit, rad; default 0.02
    pub joint_stop_rad: f64,
    /// xi: joint damper gain, 1/s; default 1.0
    pub joint_damper_gain: f64,
    /// d_i: a collision damper is active when a pair's signed distance is below this, m; default 0.3
    pub collision_influence_m: f64,
    /// d_s: clearance at which the collision damper stops an approach, m; default 0.03
    pub collision_stop_m: f64,
    /// xi_c: collision damper gain, 1/s; default 1.0
    pub collision_damper_gain: f64,
    /// rho (quadratic) and sigma (linear) cost of the collision slacks; defaults 1e4 and 1e2
    pub slack_quadratic: f64,
    pub slack_linear: f64,
    /// the robot's collision shapes, self pairs and margin; default: the robot file's
    pub collision: RobotGeometry,
    /// collision rows at most (the closest pairs within `collision_influence_m`); default 8
    pub collision_rows: usize,
    /// failed QPs bridged by braking before a latched safe stop; default 10 (0.1 s at 100 Hz)
    pub max_hold_ticks: usize,
    /// deceleration limits while braking, per control; default 20 for base controls, 5 for joints
    pub stop_decel: Vec<f64>,
    /// interior-point iterations per QP; default 100
    pub qp_max_iter: u32,
}

impl IkWbcSettings {
    pub fn for_robot(model: &RobotModel) -> Self {
        let nb = model.base().n_controls();
        IkWbcSettings {
            tick_s: 0.01,
            task_gain: 1.0,
            task_rate_max: 0.8,
            manipulability_gain: 1.0,
            base_heading_gain: 0.5,
            task_stiffening_error_m: 0.05,
            task_stiffening_max: 100.0,
            manipulability_eps: 1e-6,
            control_cost: (0..model.nu())
                .map(|i| if i < nb { 1e-3 } else { 1e-2 })
                .collect(),
            joint_influence_rad: 0.5,
            joint_stop_rad: 0.02,
            joint_damper_gain: 1.0,
            collision_influence_m: 0.3,
            collision_stop_m: 0.03,
            collision_damper_gain: 1.0,
            slack_quadratic: 1e4,
            slack_linear: 1e2,
            collision: model.collision().clone(),
            collision_rows: 8,
            max_hold_ticks: 10,
            stop_decel: (0..model.nu())
                .map(|i| if i < nb { 20.0 } else { 5.0 })
                .collect(),
            qp_max_iter: 100,
        }
    }

    pub(super) fn validate(&self, nu: usize) -> Result<(), OcpError> {
        let bad = |what: String| Err(OcpError::Settings(format!("ik-wbc: {what}")));
        let positive = [
            ("tick_s", self.tick_s),
            ("task_rate_max", self.task_rate_max),
            ("joint_damper_gain", self.joint_damper_gain),
            ("collision_damper_gain", self.collision_damper_gain),
        ];
        for (name, v) in positive {
            // task_rate_max may be +inf (no cap)
            if v.is_nan() || v <= 0.0 || (name != "task_rate_max" && !v.is_finite()) {
                return bad(format!("{name} = {v} must be > 0"));
            }
        }
        let non_negative = [
            ("task_gain", self.task_gain),
            ("manipulability_gain", self.manipulability_gain),
            ("base_heading_gain", self.base_heading_gain),
            ("task_stiffening_error_m", self.task_stiffening_error_m),
            ("manipulability_eps", self.manipulability_eps),
            ("joint_stop_rad", self.joint_stop_rad),
            ("collision_stop_m", self.collision_stop_m),
            ("slack_quadratic", self.slack_quadratic),
            ("slack_linear", self.slack_linear),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} = {v} must be finite and >= 0"));
            }
        }
        if !(self.joint_influence_rad.is_finite() && self.joint_influence_rad > self.joint_stop_rad)
        {
            return bad(format!(
                "joint_influence_rad = {} must be finite and > joint_stop_rad = {}",
                self.joint_influence_rad, self.joint_stop_rad
            ));
        }
        if !(self.collision_influence_m.is_finite()
            && self.collision_influence_m > self.collision_stop_m)
        {
            return bad(format!(
                "collision_influence_m = {} must be finite and > collision_stop_m = {}",
                self.collision_influence_m, self.collision_stop_m
            ));
        }
        if !(self.task_stiffening_max.is_finite() && self.task_stiffening_max >= 1.0) {
            return bad(format!(
                "task_stiffening_max = {} must be finite and >= 1",
                self.task_stiffening_max
            ));
        }
        if self.slack_quadratic <= 0.0 && !self.collision.shapes.is_empty() {
            return bad("slack_quadratic must be > 0 when there are collision shapes".into());
        }
        if self.control_cost.len() != nu
            || self
                .control_cost
                .iter()
                .any(|r| !(r.is_finite() && *r > 0.0))
        {
            // R > 0 keeps the QP strictly convex when no task is active
            return bad(format!("control_cost needs {nu} finite entries > 0"));
        }
        if self.stop_decel.len() != nu
            || self.stop_decel.iter().any(|r| !(r.is_finite() && *r > 0.0))
        {
            return bad(format!("stop_decel needs {nu} finite entries > 0"));
        }
        if self.qp_max_iter == 0 {
            return bad("qp_max_iter must be at least 1".into());
        }
        Ok(())
    }
}
