//! Set-up shared by the core's integration tests.
use std::path::Path;
use std::sync::Arc;
use wbmpc_core::model::RobotModel;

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
