//! `--qp clarabel|riccati`: which QP backend the RTI solver uses.
use anyhow::Result;
use wbmpc_core::solver::{
    ClarabelBackend, ClarabelSettings, QpBackend, RiccatiBackend, RiccatiSettings,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QpChoice {
    /// Clarabel interior point on the sparse QP (structure built once, values updated in place)
    Clarabel,
    /// wbmpc's structure-exploiting interior point (Riccati recursion per iteration)
    Riccati,
}

impl QpChoice {
    pub fn build(self) -> Result<Box<dyn QpBackend>> {
        Ok(match self {
            QpChoice::Clarabel => Box::new(ClarabelBackend::new(ClarabelSettings::default())?),
            QpChoice::Riccati => Box::new(RiccatiBackend::new(RiccatiSettings::default())?),
        })
    }
}
