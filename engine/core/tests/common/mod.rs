//! Set-up shared by the core's integration tests (each test file uses part of it).
#![allow(dead_code)]
use std::path::Path;
use std::sync::Arc;
use wbmpc_core::model::RobotModel;
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, QpStatus, RiccatiBackend,
    RiccatiSettings,
};

/// The shipped robot (sim/robots/panda-diffdrive).
pub fn panda() -> Arc<RobotModel> {
    Arc::new(
        RobotModel::resolve(
            "panda-diffdrive",
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots"),
        )
        .unwrap(),
    )
}

/// Clarabel at tolerances tight enough that agreement to 1e-6 is a property of the solutions, not of
/// the stopping rule (at its defaults Clarabel itself moves by up to a few 1e-6 on the synthetic QPs).
pub fn tight_clarabel() -> ClarabelBackend {
    ClarabelBackend::new(ClarabelSettings {
        tol_gap: 1e-11,
        tol_feas: 1e-11,
        ..Default::default()
    })
    .unwrap()
}

/// The Riccati interior point's settings for the cross-checks: residuals 1e-10, complementarity
/// 1e-13, cold starts.
pub fn tight_riccati_settings() -> RiccatiSettings {
    RiccatiSettings {
        tol: 1e-10,
        tol_comp: 1e-13,
        warm_start: false,
        ..Default::default()
    }
}

pub fn tight_riccati() -> RiccatiBackend {
    RiccatiBackend::new(tight_riccati_settings()).unwrap()
}

/// Solve `qp` with `b` from a zero solution buffer: the status and the solution.
pub fn solve_cold(qp: &OcpQp, b: &mut dyn QpBackend) -> (QpStatus, OcpQpSolution) {
    let mut sol = OcpQpSolution::zeros(&qp.dims);
    let st = b.solve(qp, &mut sol);
    (st, sol)
}
