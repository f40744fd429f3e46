//! A robot you drive yourself, behind the `SimBackend` trait: where a real robot's driver plugs in.
//! This one is a tiny plant written here: every control reaches the robot through a first-order lag
//! (time constant 50 ms, as a velocity controller with limited bandwidth would), and the state moves
//! with the robot's kinematics. The session does not know; it only sees measurements.
//! Run from the repository root: `cargo run --release --example custom_backend`
use nalgebra::DVector;
use std::sync::Arc;
use wbmpc_core::model::RobotModel;
use wbmpc_runtime::{
    run_to_end, Command, Measurement, Project, RunOptions, Session, SessionSettings,
};
use wbmpc_sim::{SimBackend, SimError};

/// A whole-body robot whose controls lag the commands by a first-order filter.
struct LaggyRobot {
    model: Arc<RobotModel>,
    /// the controls the actuators actually deliver now
    applied: DVector<f64>,
    x: DVector<f64>,
    xdot: DVector<f64>,
    t: f64,
    time_constant_s: f64,
}

impl SimBackend for LaggyRobot {
    fn name(&self) -> &'static str {
        "laggy"
    }
    fn reset(&mut self, x0: &DVector<f64>) -> Result<Measurement, SimError> {
        if x0.len() != self.model.nx() {
            return Err(SimError::InvalidState(format!("{} entries", x0.len())));
        }
        self.x.copy_from(x0);
        self.applied.fill(0.0);
        self.t = 0.0;
        Ok(Measurement::new(self.t, self.x.clone()))
    }
    fn step(&mut self, cmd: &Command, dt: f64) -> Result<Measurement, SimError> {
        if cmd.u.len() != self.applied.len() || cmd.u.iter().any(|v| !v.is_finite()) {
            return Err(SimError::InvalidCommand("bad control vector".into()));
        }
        let substeps = 10;
        let h = dt / substeps as f64;
        for _ in 0..substeps {
            // first-order lag toward the command, then the robot's kinematics (explicit Euler)
            let a = h / (self.time_constant_s + h);
            self.applied += (&cmd.u - &self.applied) * a;
            self.model
                .f(self.x.as_slice(), self.applied.as_slice(), &mut self.xdot);
            self.x.axpy(h, &self.xdot, 1.0);
        }
        self.t += dt;
        Ok(Measurement::new(self.t, self.x.clone()))
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let project = Project::find()?;
    let robot = project.robot("panda-diffdrive")?;
    let world = project.world("empty")?;
    let plan = project.compile("behaviours/reach.rhai", &robot, &world)?;
    let mut session = Session::new(robot.clone(), &world, plan, SessionSettings::default())?;
    let mut laggy = LaggyRobot {
        applied: DVector::zeros(robot.nu()),
        x: DVector::zeros(robot.nx()),
        xdot: DVector::zeros(robot.nx()),
        t: 0.0,
        time_constant_s: 0.05,
        model: robot,
    };
    let outcome = run_to_end(&mut session, &mut laggy, RunOptions::default(), &mut |_| {})?;
    let m = &outcome.metrics;
    println!(
        "{} on the laggy robot: {} after {:.2} s, EE error final {:.4} m (max {:.3} m), solve median {:.2} ms",
        m.behaviour,
        if m.success { "success" } else { "FAILED" },
        m.duration_s,
        m.ee_position_error_m.r#final,
        m.ee_position_error_m.max,
        m.solve_ms.median
    );
    Ok(())
}
