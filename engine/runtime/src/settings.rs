//! `SessionSettings`: how a session controls the robot (controller, QP solver, horizon, tick), with the
//! default beside each field and `validate`, which names the field a bad value is in.
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, QpBackend, RiccatiBackend, RiccatiSettings,
};

/// Which whole-body controller a session runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// the whole-body MPC (RTI-SQP over the horizon)
    #[default]
    Wbmpc,
    /// the IK-based WBC baseline (one QP per tick, no horizon; paper IV.B after Haviland et al. 2022)
    IkWbc,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 2] = [ControllerKind::Wbmpc, ControllerKind::IkWbc];
    /// "wbmpc" or "ik-wbc"
    pub fn as_str(self) -> &'static str {
        match self {
            ControllerKind::Wbmpc => "wbmpc",
            ControllerKind::IkWbc => "ik-wbc",
        }
    }
}

impl std::str::FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| format!("unknown controller '{s}' (wbmpc or ik-wbc)"))
    }
}

/// Which QP solver the MPC uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QpSolver {
    /// wbmpc's structure-exploiting interior point (a Riccati recursion per iteration), stopped at the
    /// tolerance the RTI needs (`RiccatiSettings::rti`); the default
    #[default]
    Riccati,
    /// the same solver at full accuracy (`RiccatiSettings::default`)
    RiccatiFull,
    /// Clarabel's interior point on the sparse QP (structure built once, values updated in place)
    Clarabel,
}

impl QpSolver {
    pub const ALL: [QpSolver; 3] = [QpSolver::Riccati, QpSolver::RiccatiFull, QpSolver::Clarabel];
    /// "riccati", "riccati-full" or "clarabel"
    pub fn as_str(self) -> &'static str {
        match self {
            QpSolver::Riccati => "riccati",
            QpSolver::RiccatiFull => "riccati-full",
            QpSolver::Clarabel => "clarabel",
        }
    }
    /// A new backend of this kind with its own budget.
    pub fn build(self) -> Result<Box<dyn QpBackend>, SettingsError> {
        self.build_with_budget(None, None)
    }

    /// The iteration budget of this kind's own settings.
    pub fn default_max_iterations(self) -> usize {
        match self {
            QpSolver::Clarabel => ClarabelSettings::default().max_iter as usize,
            QpSolver::Riccati => RiccatiSettings::rti().max_iter,
            QpSolver::RiccatiFull => RiccatiSettings::default().max_iter,
        }
    }

    /// A new backend of this kind with an iteration budget and a time budget (s) per solve in place
    /// of its own (`None`: its own).
    pub fn build_with_budget(
        self,
        max_iterations: Option<usize>,
        time_limit_s: Option<f64>,
    ) -> Result<Box<dyn QpBackend>, SettingsError> {
        let bad = |field, e: &dyn std::fmt::Display| SettingsError::new(field, e.to_string());
        let riccati = |mut s: RiccatiSettings| -> Result<Box<dyn QpBackend>, SettingsError> {
            s.max_iter = max_iterations.unwrap_or(s.max_iter);
            s.time_limit_s = time_limit_s.unwrap_or(s.time_limit_s);
            Ok(Box::new(
                RiccatiBackend::new(s).map_err(|e| bad("qp_max_iterations", &e))?,
            ))
        };
        match self {
            QpSolver::Clarabel => {
                let mut s = ClarabelSettings::default();
                if let Some(n) = max_iterations {
                    s.max_iter = u32::try_from(n).unwrap_or(u32::MAX);
                }
                s.time_limit_s = time_limit_s.unwrap_or(s.time_limit_s);
                Ok(Box::new(
                    ClarabelBackend::new(s).map_err(|e| bad("qp_max_iterations", &e))?,
                ))
            }
            QpSolver::Riccati => riccati(RiccatiSettings::rti()),
            QpSolver::RiccatiFull => riccati(RiccatiSettings::default()),
        }
    }
}

impl std::str::FromStr for QpSolver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| format!("unknown QP solver '{s}' (riccati, riccati-full or clarabel)"))
    }
}

/// A setting that cannot be used: which one and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("setting '{field}': {message}")]
pub struct SettingsError {
    pub field: &'static str,
    pub message: String,
}

impl SettingsError {
    pub fn new(field: &'static str, message: impl Into<String>) -> Self {
        SettingsError {
            field,
            message: message.into(),
        }
    }
}

/// The largest QP iteration budget a session accepts.
pub const MAX_QP_ITERATIONS: usize = 1000;

/// The largest horizon a session accepts, knots: 30 s of preview at the default 0.1 s spacing; the
/// solver's work and memory grow linearly with it.
pub const MAX_HORIZON: usize = 300;

/// How a session controls the robot.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SessionSettings {
    /// the controller; default `Wbmpc`
    pub controller: ControllerKind,
    /// the MPC's QP solver; default `Riccati`
    pub qp: QpSolver,
    /// horizon N (knots 0..=N), 1..=`MAX_HORIZON`; default 20
    pub horizon: usize,
    /// spacing of the horizon's knots, s; default: the robot's `OcpSettings::for_robot` (0.1)
    pub knot_dt_s: Option<f64>,
    /// control period, s, > 0 and at most the knot spacing; default 0.01 (100 Hz)
    pub tick_s: f64,
    /// the IK-WBC baseline's task gain k, 1/s (desired task rate = k x task error); default: the
    /// baseline's own (`IkWbcSettings::task_gain`); only with `ControllerKind::IkWbc`
    pub ik_gain: Option<f64>,
    /// the MPC's QP iteration budget per tick (a warm start and its cold retry together),
    /// 1..=`MAX_QP_ITERATIONS`; default: the solver's own (`QpSolver::default_max_iterations`: 8 for
    /// riccati). A solve out of budget is applied when its iterate is good enough (`budget_limited`),
    /// else the controller holds its plan (docs/qp_budget.md)
    #[serde(default)]
    pub qp_max_iterations: Option<usize>,
    /// the MPC's QP wall-clock budget per tick, s, finite and > 0; default: none (the iteration budget
    /// bounds the work, and runs stay reproducible on a busy machine)
    #[serde(default)]
    pub qp_time_limit_s: Option<f64>,
}

impl Default for SessionSettings {
    fn default() -> Self {
        SessionSettings {
            controller: ControllerKind::Wbmpc,
            qp: QpSolver::Riccati,
            horizon: 20,
            knot_dt_s: None,
            tick_s: 0.01,
            ik_gain: None,
            qp_max_iterations: None,
            qp_time_limit_s: None,
        }
    }
}

impl SessionSettings {
    /// Refuse values a session cannot run with, naming the field.
    pub fn validate(&self) -> Result<(), SettingsError> {
        if self.horizon == 0 || self.horizon > MAX_HORIZON {
            return Err(SettingsError::new(
                "horizon",
                format!("{} knots is outside 1..={MAX_HORIZON}", self.horizon),
            ));
        }
        if !(self.tick_s.is_finite() && self.tick_s > 0.0) {
            return Err(SettingsError::new(
                "tick_s",
                format!("{} s must be finite and > 0", self.tick_s),
            ));
        }
        if let Some(dt) = self.knot_dt_s {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(SettingsError::new(
                    "knot_dt_s",
                    format!("{dt} s must be finite and > 0"),
                ));
            }
            if self.tick_s > dt + 1e-12 {
                return Err(SettingsError::new(
                    "tick_s",
                    format!("{} s is longer than the knot spacing {dt} s", self.tick_s),
                ));
            }
        }
        if let Some(n) = self.qp_max_iterations {
            if n == 0 || n > MAX_QP_ITERATIONS {
                return Err(SettingsError::new(
                    "qp_max_iterations",
                    format!("{n} iterations is outside 1..={MAX_QP_ITERATIONS}"),
                ));
            }
        }
        if let Some(t) = self.qp_time_limit_s {
            if !(t.is_finite() && t > 0.0) {
                return Err(SettingsError::new(
                    "qp_time_limit_s",
                    format!("{t} s must be finite and > 0"),
                ));
            }
        }
        match (self.ik_gain, self.controller) {
            (Some(_), ControllerKind::Wbmpc) => Err(SettingsError::new(
                "ik_gain",
                "is the IK-WBC baseline's task gain: use it with the ik-wbc controller",
            )),
            (Some(k), _) if !k.is_finite() => Err(SettingsError::new(
                "ik_gain",
                format!("{k} 1/s must be finite"),
            )),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_name_their_field() {
        assert_eq!(SessionSettings::default().validate(), Ok(()));
        let bad = |f: fn(&mut SessionSettings)| {
            let mut s = SessionSettings::default();
            f(&mut s);
            s.validate().unwrap_err().field
        };
        assert_eq!(bad(|s| s.horizon = 0), "horizon");
        assert_eq!(bad(|s| s.horizon = 100_000), "horizon");
        assert_eq!(bad(|s| s.tick_s = f64::NAN), "tick_s");
        assert_eq!(bad(|s| s.tick_s = -0.01), "tick_s");
        assert_eq!(bad(|s| s.knot_dt_s = Some(0.0)), "knot_dt_s");
        assert_eq!(bad(|s| s.knot_dt_s = Some(0.005)), "tick_s");
        assert_eq!(bad(|s| s.ik_gain = Some(1.0)), "ik_gain");
        assert_eq!(bad(|s| s.qp_max_iterations = Some(0)), "qp_max_iterations");
        assert_eq!(
            bad(|s| s.qp_max_iterations = Some(MAX_QP_ITERATIONS + 1)),
            "qp_max_iterations"
        );
        assert_eq!(bad(|s| s.qp_time_limit_s = Some(0.0)), "qp_time_limit_s");
        assert_eq!(
            bad(|s| s.qp_time_limit_s = Some(f64::INFINITY)),
            "qp_time_limit_s"
        );
        let e = SessionSettings {
            qp_max_iterations: Some(0),
            ..SessionSettings::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "setting 'qp_max_iterations': 0 iterations is outside 1..=1000"
        );
    }

    #[test]
    fn names_round_trip() {
        for k in QpSolver::ALL {
            assert_eq!(k.as_str().parse::<QpSolver>(), Ok(k));
        }
        for k in ControllerKind::ALL {
            assert_eq!(k.as_str().parse::<ControllerKind>(), Ok(k));
        }
        assert!("osqp".parse::<QpSolver>().unwrap_err().contains("riccati"));
    }
}
