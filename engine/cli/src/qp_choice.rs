//! `--qp clarabel|riccati|riccati-full`: which QP backend the RTI solver uses.
use anyhow::Result;
use wbmpc_core::solver::{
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

impl QpChoice {
    pub fn build(self) -> Result<Box<dyn QpBackend>> {
        Ok(match self {
            QpChoice::Clarabel => Box::new(ClarabelBackend::new(ClarabelSettings::default())?),
            QpChoice::Riccati => Box::new(RiccatiBackend::new(RiccatiSettings::rti())?),
            QpChoice::RiccatiFull => Box::new(RiccatiBackend::new(RiccatiSettings::default())?),
        })
    }
}
