//! `--qp clarabel|riccati|riccati-full`: which QP backend the RTI solver uses.
use anyhow::Result;
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, QpBackend, RiccatiBackend, RiccatiSettings,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QpChoice {
    /// Clarabel interior point on the sparse QP (structure built once, values updated in place)
    Clarabel,
    /// wbmpc's structure-exploiting interior point (Riccati recursion per iteration), stopped at the
    /// tolerance the RTI controller needs (residuals 1e-8, complementarity 1e-9)
    Riccati,
    /// the same solver at full accuracy (residuals 1e-9, complementarity 1e-11, refinement), as in the
    /// cross-check against Clarabel
    RiccatiFull,
}

/// The default backend, chosen by the benchmark: on the reference scenario (`wbmpc bench`) the Riccati
/// interior point's whole tick is 3-5x faster than Clarabel's (median 0.37-0.72 ms against 1.5-2.4 ms,
/// run side by side) with the same phase-A tracking, and in the pybullet door run its median solve
/// is 0.8 ms against Clarabel's 2.3-2.6 ms.
impl Default for QpChoice {
    fn default() -> Self {
        QpChoice::Riccati
    }
}

impl QpChoice {
    pub fn build(self) -> Result<Box<dyn QpBackend>> {
        Ok(match self {
            QpChoice::Clarabel => Box::new(ClarabelBackend::new(ClarabelSettings::default())?),
            QpChoice::Riccati => Box::new(RiccatiBackend::new(RiccatiSettings::rti())?),
            QpChoice::RiccatiFull => Box::new(RiccatiBackend::new(RiccatiSettings::default())?),
        })
    }
}
