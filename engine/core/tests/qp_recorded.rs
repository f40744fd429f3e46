//! The Clarabel cross-check on real QPs: the QPs of the reference scenario's closed loop (RTI on the
//! exact model, Clarabel driving), re-solved by the Riccati interior point, and the recorded QP set in
//! tests/data/qp_set (active collision rows, active joint limits, infeasible and ill-conditioned ones).
//!
//! Regenerate the set: `WBMPC_REGENERATE_QP_SET=1 cargo test -p wbmpc-core --test qp_recorded`
mod common;
use common::{tight_clarabel, tight_riccati};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use wbmpc_core::model::{Rk4Workspace, RobotModel};
use wbmpc_core::ocp::Ocp;
use wbmpc_core::qp::dump::{max_primal_diff, QpDump};
use wbmpc_core::qp::{
    ClarabelBackend, ClarabelSettings, OcpQp, OcpQpSolution, QpBackend, QpStatus, RiccatiBackend,
    RiccatiSettings,
};
use wbmpc_core::reference_scenario::{PhaseErrors, ReferenceScenario};
use wbmpc_core::solver::{ControllerSettings, MpcController, RtiSolver};

/// Solves with `inner` and keeps every QP with its outcome.
struct Recorder {
    inner: Box<dyn QpBackend>,
    tick: usize,
    out: Arc<Mutex<Vec<QpDump>>>,
}

impl QpBackend for Recorder {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn solve(&mut self, qp: &OcpQp, sol: &mut OcpQpSolution) -> QpStatus {
        let st = self.inner.solve(qp, sol);
        let dump = QpDump::new(format!("reference scenario, qp {}", self.tick), qp.clone())
            .with_result(self.inner.name(), st, Some(sol.clone()));
        self.out.lock().unwrap().push(dump);
        self.tick += 1;
        st
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct LoopResult {
    qps: Vec<QpDump>,
    final_error_a: f64,
    final_error_b: f64,
    statuses: Vec<Option<QpStatus>>,
}

/// The reference scenario, closed loop on the exact model (RK4, 10 substeps), QPs by `backend`.
fn closed_loop(backend: Box<dyn QpBackend>) -> LoopResult {
    let model =
        Arc::new(RobotModel::resolve("panda-diffdrive", &root().join("sim/robots")).unwrap());
    let sc = ReferenceScenario::new(model.clone(), 20);
    let ocp = Ocp::new(model.clone(), sc.tasks.clone(), sc.settings.clone()).unwrap();
    let mut params = ocp.new_params();
    let out = Arc::new(Mutex::new(Vec::new()));
    let rec = Recorder {
        inner: backend,
        tick: 0,
        out: out.clone(),
    };
    let rti = RtiSolver::new(ocp, Box::new(rec));
    let mut cs = ControllerSettings::for_controls(model.base().n_controls(), model.nu());
    cs.tick_s = sc.tick_s;
    let mut ctl = MpcController::new(rti, cs);
    let mut ws = Rk4Workspace::new(&model);
    let mut x = sc.x0.clone();
    let mut errors = PhaseErrors::default();
    let mut statuses = Vec::new();
    for tick in 0..sc.ticks {
        sc.params_at(tick, &mut params);
        let report = ctl.tick(&x, &params, &sc.obstacles);
        statuses.push(report.qp_status);
        let (u, _) = ctl.command();
        x = model.integrate(x.as_slice(), u.as_slice(), sc.tick_s, 10, &mut ws);
        sc.record_phase_end(tick, x.as_slice(), &mut errors);
    }
    let qps = std::mem::take(&mut *out.lock().unwrap());
    LoopResult {
        qps,
        final_error_a: errors.a,
        final_error_b: errors.b,
        statuses,
    }
}

/// Both backends at tight tolerances on one QP: same status class; when solved, the same primal
/// solution to 1e-6, or (on QPs that are flat in some direction, where no interior point pins the
/// solution to 1e-6) the same objective to 1e-9 relative with both points feasible to 1e-8.
/// Returns the primal difference (NaN when not solved).
fn cross_check(qp: &OcpQp, what: &str) -> (QpStatus, f64, bool) {
    let mut broke_down = false;
    let mut c = tight_clarabel();
    let mut sc = OcpQpSolution::zeros(&qp.dims);
    let stc = c.solve(qp, &mut sc);
    let mut r = tight_riccati();
    let mut sr = OcpQpSolution::zeros(&qp.dims);
    let mut str_ = r.solve(qp, &mut sr);
    if stc.is_usable() && str_ != QpStatus::Solved {
        // Known weakness: at tol 1e-10 the Riccati IPM can stop short of the tolerance on a QP that it
        // solves at 1e-9 (its Newton step turns non-finite once barrier terms reach ~1e20; it then
        // returns the last iterate as reduced accuracy). Counted by the caller; must stay rare.
        broke_down = true;
        eprintln!(
            "{what}: tight riccati {str_:?} ({:?}), re-solved at 1e-9",
            r.info()
        );
        r = RiccatiBackend::new(RiccatiSettings {
            tol: 1e-9,
            tol_comp: 1e-12,
            warm_start: false,
            ..Default::default()
        })
        .unwrap();
        sr = OcpQpSolution::zeros(&qp.dims);
        str_ = r.solve(qp, &mut sr);
    }
    assert_eq!(
        stc.class(),
        str_.class(),
        "{what}: clarabel {stc:?}, riccati {str_:?} ({:?})",
        r.info()
    );
    if !stc.is_usable() {
        return (str_, f64::NAN, broke_down);
    }
    let diff = max_primal_diff(&sc, &sr);
    if diff > 1e-6 {
        let (fc, fr) = (qp.objective(&sc), qp.objective(&sr));
        let rel = (fc - fr).abs() / (1.0 + fc.abs());
        assert!(
            rel < 1e-9 && qp.violation(&sc) < 1e-8 && qp.violation(&sr) < 1e-8,
            "{what}: primal difference {diff:e}, objectives {fc:e} / {fr:e}"
        );
    }
    (str_, diff, broke_down)
}

#[test]
fn closed_loop_qps_match_clarabel() {
    let r = closed_loop(Box::new(
        ClarabelBackend::new(ClarabelSettings::default()).unwrap(),
    ));
    assert!(r.qps.len() >= 200);
    let mut within = 0;
    let mut worst = 0.0f64;
    let mut breakdowns = 0;
    for (i, d) in r.qps.iter().enumerate() {
        let (st, diff, broke_down) = cross_check(&d.qp, &format!("closed-loop qp {i}"));
        breakdowns += usize::from(broke_down);
        assert_eq!(st, QpStatus::Solved, "closed-loop qp {i}");
        worst = worst.max(diff);
        within += usize::from(diff <= 1e-6);
    }
    eprintln!(
        "{within} of {} closed-loop QPs agree to 1e-6, worst {worst:e}",
        r.qps.len()
    );
    assert!(
        breakdowns * 100 <= r.qps.len(),
        "{breakdowns} Riccati breakdowns at tol 1e-10"
    );
    // the others are flat in some direction (equal objectives, checked above); they must stay rare
    assert!(
        within * 100 >= r.qps.len() * 95,
        "only {within} of {} within 1e-6",
        r.qps.len()
    );
}

/// The closed loop driven by the Riccati backend. Phase A (target A, ticks 0-99) ends within 0.1 mm of
/// the Clarabel-driven loop. Phase B is path-sensitive: QP solutions differing by 1e-8 lead to
/// different paths, some of which end in a ~2 cm limit cycle of the Gauss-Newton RTI against the joint
/// limits, whichever backend solves the QPs (Clarabel at tol 1e-10 does too: the
/// `closed_loop_sensitivity` example). Which path a setting takes is not a property of the solver, so
/// phase B is held only to that band.
#[test]
fn riccati_closed_loop_tracks_like_clarabel() {
    let c = closed_loop(Box::new(
        ClarabelBackend::new(ClarabelSettings::default()).unwrap(),
    ));
    let r = closed_loop(Box::new(
        RiccatiBackend::new(RiccatiSettings::default()).unwrap(),
    ));
    let cold = closed_loop(Box::new(
        RiccatiBackend::new(RiccatiSettings {
            warm_start: false,
            ..Default::default()
        })
        .unwrap(),
    ));
    // the controller's tolerance (what `--qp riccati` runs)
    let rti = closed_loop(Box::new(
        RiccatiBackend::new(RiccatiSettings::rti()).unwrap(),
    ));
    eprintln!(
        "final EE errors [m]: clarabel A {:.3e} B {:.3e}; riccati warm A {:.3e} B {:.3e}; riccati cold A {:.3e} B {:.3e}; riccati rti A {:.3e} B {:.3e}",
        c.final_error_a, c.final_error_b, r.final_error_a, r.final_error_b, cold.final_error_a, cold.final_error_b, rti.final_error_a, rti.final_error_b
    );
    for l in [&r, &cold, &rti] {
        assert!((c.final_error_a - l.final_error_a).abs() < 1e-4);
        assert!(l.final_error_a < 1e-3 && l.final_error_b < 3e-2);
        let used = l
            .statuses
            .iter()
            .filter(|s| s.is_some_and(|s| s.is_usable()))
            .count();
        assert!(used >= 195, "riccati solved only {used} of 200 ticks");
    }
}

fn set_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/qp_set")
}

/// Pick the recorded set from closed loops: the first QP (cold, converging), QPs with active
/// collision rows, with active joint limits and saturated velocities, a real infeasible QP of the
/// Riccati-driven loop (if one occurs), and two made from real ones: ill-conditioned (Hessian blocks
/// scaled over 8 orders of magnitude) and infeasible (a joint limit no control can reach).
fn build_set() -> Vec<QpDump> {
    let c = closed_loop(Box::new(
        ClarabelBackend::new(ClarabelSettings::default()).unwrap(),
    ));
    let r = closed_loop(Box::new(
        RiccatiBackend::new(RiccatiSettings::default()).unwrap(),
    ));
    let active =
        |d: &QpDump, f: fn(&OcpQpSolution) -> &Vec<nalgebra::DVector<f64>>, from: usize| {
            d.solution.as_ref().map_or(0, |s| {
                f(s).iter()
                    .map(|l| {
                        l.rows(from, l.len() - from.min(l.len()))
                            .iter()
                            .filter(|v| v.abs() > 1e-6)
                            .count()
                    })
                    .sum::<usize>()
            })
        };
    let mut set = Vec::new();
    let mut push = |name: &str, d: &QpDump| {
        let mut d = d.clone();
        d.label = format!("{name}: {}", d.label);
        set.push((name.to_string(), d));
    };
    push("first", &c.qps[0]);
    if let Some(d) = c
        .qps
        .iter()
        .filter(|d| active(d, |s| &s.lam_g, 0) > 0)
        .max_by_key(|d| active(d, |s| &s.lam_g, 0))
    {
        push("collision_active", d);
    }
    if let Some(d) = c
        .qps
        .iter()
        .filter(|d| active(d, |s| &s.lam_x, 3) > 0)
        .max_by_key(|d| active(d, |s| &s.lam_x, 3))
    {
        push("joint_limits_active", d);
    }
    if let Some(d) = c.qps.iter().max_by_key(|d| active(d, |s| &s.lam_u, 0)) {
        push("velocities_saturated", d);
    }
    push("steady", &c.qps[c.qps.len() - 1]);
    if let Some(d) = r
        .qps
        .iter()
        .find(|d| d.status == Some(QpStatus::PrimalInfeasible))
    {
        push("infeasible_real", d); // from the Riccati-driven loop
    }
    let mut ill = c.qps[c.qps.len() / 2].clone();
    for (k, q) in ill.qp.q_mat.iter_mut().enumerate() {
        *q *= if k % 2 == 0 { 1e4 } else { 1e-4 };
    }
    ill.solution = None;
    ill.status = None;
    push("ill_conditioned", &ill);
    let mut inf = c.qps[40].clone();
    inf.qp.x_lb[3][5] = 50.0;
    inf.qp.x_ub[3][5] = 51.0;
    inf.solution = None;
    inf.status = None;
    push("infeasible_joint_limit", &inf);
    // outcome of a tight Clarabel solve is what the file records
    set.into_iter()
        .map(|(name, mut d)| {
            let mut cl = tight_clarabel();
            let mut s = OcpQpSolution::zeros(&d.qp.dims);
            let st = cl.solve(&d.qp, &mut s);
            d.backend = Some("clarabel".into());
            d.status = Some(st);
            d.solution = st.is_usable().then_some(s);
            d.label = format!("{name} | {}", d.label);
            d
        })
        .collect()
}

#[test]
fn recorded_qp_set_matches_clarabel() {
    if std::env::var("WBMPC_REGENERATE_QP_SET").is_ok() {
        let dir = set_dir();
        std::fs::create_dir_all(&dir).unwrap();
        for old in std::fs::read_dir(&dir).unwrap() {
            let p = old.unwrap().path();
            if p.extension().is_some_and(|e| e == "json") {
                std::fs::remove_file(p).unwrap();
            }
        }
        for d in build_set() {
            let name = d.label.split(" | ").next().unwrap().to_string();
            d.save(&dir.join(format!("{name}.json"))).unwrap();
        }
    }
    let mut files: Vec<_> = std::fs::read_dir(set_dir())
        .expect("tests/data/qp_set exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert!(files.len() >= 7, "the recorded set has {} QPs", files.len());
    let mut infeasible = 0;
    for f in &files {
        let d = QpDump::load(f).unwrap();
        let what = f.file_name().unwrap().to_string_lossy().to_string();
        let (st, _, _) = cross_check(&d.qp, &what);
        assert_eq!(
            Some(st.class()),
            d.status.map(|s| s.class()),
            "{what}: the recorded status class"
        );
        if let (Some(old), true) = (&d.solution, st.is_usable()) {
            let mut r = tight_riccati();
            let mut s = OcpQpSolution::zeros(&d.qp.dims);
            let _ = r.solve(&d.qp, &mut s);
            let diff = max_primal_diff(old, &s);
            let (fo, fr) = (d.qp.objective(old), d.qp.objective(&s));
            assert!(
                diff < 1e-6 || (fo - fr).abs() / (1.0 + fo.abs()) < 1e-9,
                "{what}: {diff:e} from the recorded solution"
            );
        }
        infeasible += usize::from(st == QpStatus::PrimalInfeasible);
    }
    assert!(infeasible >= 1, "the set must hold an infeasible QP");
}

/// A QP of the door run (`wbmpc run behaviours/door.rhai --sim pybullet --world door --qp riccati
/// --dump-qp DIR`, stage `open` at t = 12.17 s) on which the Riccati interior point broke down: at a
/// strongly active row lam / t reached 1e20 and the Newton step became NaN one iteration before
/// convergence. A non-finite step is never taken now; the last iterate is classified (here reduced
/// accuracy) and must be close to Clarabel's solution.
#[test]
fn door_qp_with_a_strongly_active_row_is_solved_near_clarabel() {
    let f = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/door_qps/open_stage_strongly_active.json");
    let d = QpDump::load(&f).unwrap();
    let mut c = tight_clarabel();
    let mut sc = OcpQpSolution::zeros(&d.qp.dims);
    assert_eq!(c.solve(&d.qp, &mut sc), QpStatus::Solved);
    for settings in [RiccatiSettings::rti(), RiccatiSettings::default()] {
        let mut r = RiccatiBackend::new(settings).unwrap();
        let mut sr = OcpQpSolution::zeros(&d.qp.dims);
        let st = r.solve(&d.qp, &mut sr);
        assert!(st.is_usable(), "{st:?} ({:?})", r.info());
        let diff = max_primal_diff(&sc, &sr);
        let du0 = (&sc.u[0] - &sr.u[0]).amax();
        eprintln!(
            "door QP: {st} in {} iterations, primal diff {diff:.2e}, u0 diff {du0:.2e}",
            sr.iterations
        );
        assert!(diff < 1e-4 && du0 < 1e-6, "primal {diff:e}, u0 {du0:e}");
    }
}

/// QPs of the pybullet door run, one per stage (grasp, open, block, exit: collision rows against the
/// walls, the frame and the moving leaf), cross-checked like the recorded set. The breakdown QP of the
/// test above is held to its own, looser bound: the Riccati interior point reaches only reduced
/// accuracy there (primal within 2e-5 of Clarabel, objective within 1e-8). Recorded by `wbmpc run behaviours/door.rhai --sim pybullet --world door --dump-qp DIR
/// --dump-qp-every 500` (tick 500 = 5 s) and copied to tests/data/door_qps.
#[test]
fn door_run_qps_match_clarabel() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/door_qps");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("tests/data/door_qps exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .filter(|p| !p.ends_with("open_stage_strongly_active.json"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{} door QPs", files.len());
    for f in &files {
        let d = QpDump::load(f).unwrap();
        let what = f.file_name().unwrap().to_string_lossy().to_string();
        assert!(
            d.qp.dims.ng.iter().sum::<usize>() > 0,
            "{what}: no collision rows"
        );
        let (st, diff, _) = cross_check(&d.qp, &what);
        assert!(st.is_usable(), "{what}: {st:?}");
        eprintln!("{what}: {st}, primal difference to Clarabel {diff:.2e}");
    }
}
