//! The minimal embedding of wbmpc: load the robot and world, compile `behaviours/reach.rhai`, run it
//! on the kinematic simulator tick by tick, and print the final EE error.
//! Run from the repository root: `cargo run --release --example embed`
use wbmpc_runtime::{Project, Session, SessionSettings};
use wbmpc_sim::{KinematicSim, SimBackend};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let project = Project::find()?; // the folder with sim/robots and stdlib/
    let robot = project.robot("panda-diffdrive")?;
    let world = project.world("empty")?;
    let plan = project.compile("behaviours/reach.rhai", &robot, &world)?;
    let mut session = Session::new(robot.clone(), &world, plan, SessionSettings::default())?;
    let mut sim = KinematicSim::new(robot, 10);
    let tick_s = session.tick_s();
    let mut measurement = sim.reset(session.start_state())?;
    let mut ee_error_m = None;
    for _ in 0..6000 {
        let out = session.feedback(&measurement)?; // the QP at the measured state
        ee_error_m = out.record.ee_error_m();
        if out.finished.is_some() {
            break;
        }
        let command = out.command.clone();
        session.prepare(measurement.t + tick_s); // linearise before the next measurement
        measurement = sim.step(&command, tick_s)?;
    }
    match ee_error_m {
        Some(e) => println!("final EE error {e:.15e} m after {:.2} s", measurement.t),
        None => println!("the behaviour has no EE reference"),
    }
    Ok(())
}
