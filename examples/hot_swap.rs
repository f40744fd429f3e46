//! Replace the running plan from code, the mechanism `wbmpc run --watch` uses: run `reach.rhai`
//! for 2 s, compile an edited version (another target) and swap it in now; the robot goes on to the
//! new target without stopping.
//! Run from the repository root: `cargo run --release --example hot_swap`
use wbmpc_behaviour::SwapMode;
use wbmpc_runtime::{Project, Session, SessionSettings};
use wbmpc_sim::{KinematicSim, SimBackend};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let project = Project::find()?;
    let robot = project.robot("panda-diffdrive")?;
    let world = project.world("empty")?;
    let original = project.root().join("behaviours/reach.rhai");
    let plan = project.compile(&original, &robot, &world)?;
    // the edit: the same behaviour with the target 0.1 m closer and 0.15 m higher, saved beside the original's folder
    // so that its imports resolve the same way
    let text = std::fs::read_to_string(&original)?;
    let edited_text = text.replace("vec3(1.3, 0.2, 0.7)", "vec3(1.2, 0.2, 0.85)");
    assert_ne!(
        text, edited_text,
        "the example's edit no longer applies to reach.rhai"
    );
    let edited = std::env::temp_dir().join(format!("wbmpc-hot-swap-{}.rhai", std::process::id()));
    std::fs::write(&edited, edited_text)?;
    let edited_plan = project.compile(&edited, &robot, &world);
    let _ = std::fs::remove_file(&edited);
    let edited_plan = edited_plan?;

    let mut session = Session::new(robot.clone(), &world, plan, SessionSettings::default())?;
    let mut sim = KinematicSim::new(robot, 10);
    let tick_s = session.tick_s();
    let mut m = sim.reset(session.start_state())?;
    let mut swapped = false;
    loop {
        if !swapped && m.t >= 2.0 {
            session.swap_plan(edited_plan.clone(), SwapMode::Immediately)?;
            swapped = true;
        }
        let out = session.feedback(&m)?;
        for d in &out.record.diagnostics {
            println!("[{}] {d}", d.level.as_str());
        }
        if out.finished.is_some() {
            break;
        }
        if ((m.t * 100.0).round() as u64).is_multiple_of(100) {
            let r = out.record;
            println!(
                "t = {:5.2} s  stage {:<5} plan {}  EE z {:.3} m (reference {:.3} m)",
                r.t,
                r.stage,
                &r.plan_version[..8.min(r.plan_version.len())],
                r.ee_position[2],
                r.ee_reference.map_or(f64::NAN, |p| p[2])
            );
        }
        let command = out.command.clone();
        session.prepare(m.t + tick_s);
        m = sim.step(&command, tick_s)?;
    }
    println!("plan versions: {:?}", session.plan_versions());
    Ok(())
}
