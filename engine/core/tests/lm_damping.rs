//! The adaptive Levenberg-Marquardt term of the RTI: the QP's Gauss-Newton model of the cost (which the
//! adaptation compares with the cost of the new plan), the adaptation rule, and its settings.
mod common;
use common::panda;
use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wbmpc_core::ocp::{Ocp, OcpError, Trajectory};
use wbmpc_core::qp::{OcpQp, OcpQpSolution};
use wbmpc_core::reference_scenario::ReferenceScenario;

fn random_vec(n: usize, scale: f64, rng: &mut ChaCha8Rng) -> DVector<f64> {
    DVector::from_fn(n, |_, _| scale * rng.gen_range(-1.0..1.0))
}

/// The reference scenario's OCP at tick 40 (the target has moved away), linearised around a perturbed
/// trajectory, with the manipulability term on and a previous control (every cost term is live).
fn linearised() -> (Ocp, wbmpc_core::ocp::HorizonParams, Trajectory, OcpQp) {
    let model = panda();
    let sc = ReferenceScenario::new(model.clone(), 20);
    let mut settings = sc.settings.clone();
    settings.control_rate_cost = vec![1e-2; model.nu()];
    let mut ocp = Ocp::new(model.clone(), sc.tasks.clone(), settings).unwrap();
    let mut params = ocp.new_params();
    sc.params_at(40, &mut params);
    for w in params.manipulability_weight.iter_mut() {
        *w = 0.01;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let d = ocp.dims().clone();
    let mut traj = Trajectory::constant(&sc.x0, d.n, d.nu);
    for x in traj.x.iter_mut() {
        *x += random_vec(d.nx, 0.05, &mut rng);
    }
    for u in traj.u.iter_mut() {
        *u = random_vec(d.nu, 0.3, &mut rng);
    }
    ocp.set_previous_control(Some(&random_vec(d.nu, 0.3, &mut rng)));
    let mut qp = OcpQp::zeros(d.clone());
    ocp.linearize(&traj, &params, &sc.obstacles, &mut qp);
    (ocp, params, traj, qp)
}

#[test]
fn cost_matches_the_cost_the_linearisation_saw() {
    let (mut ocp, params, traj, _) = linearised();
    let a = ocp.linearized_cost();
    let b = ocp.cost(&traj, &params);
    assert!(a > 0.0 && (a - b).abs() <= 1e-12 * a, "{a} vs {b}");
}

/// The QP objective (without the damping term) is the Gauss-Newton model of the cost: its gradient is
/// exact, so its error falls with the square of the step (a wrong gradient would make it linear; the
/// second-order terms are Gauss-Newton's and not checked here).
#[test]
fn the_qp_models_the_cost_to_first_order() {
    let (mut ocp, params, traj, qp) = linearised();
    let d = ocp.dims().clone();
    let lm = ocp.lm_damping();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut dir = OcpQpSolution::zeros(&d);
    for x in dir.x.iter_mut() {
        *x = random_vec(d.nx, 1.0, &mut rng);
    }
    for u in dir.u.iter_mut() {
        *u = random_vec(d.nu, 1.0, &mut rng);
    }
    let mut model_error = |eps: f64| {
        let mut step = dir.clone();
        let mut moved = traj.clone();
        let mut sq = 0.0;
        for (k, x) in step.x.iter_mut().enumerate() {
            *x *= eps;
            moved.x[k] += &*x;
            sq += x.norm_squared();
        }
        for (k, u) in step.u.iter_mut().enumerate() {
            *u *= eps;
            moved.u[k] += &*u;
            sq += u.norm_squared();
        }
        let change = qp.objective(&step) - lm * sq;
        let model = ocp.linearized_cost() + change;
        ((ocp.cost(&moved, &params) - model).abs(), change.abs())
    };
    let (e3, c3) = model_error(1e-3);
    let (e4, _) = model_error(1e-4);
    assert!(e3 < 0.05 * c3, "model error {e3} against its change {c3}");
    assert!(
        e4 < 0.02 * e3,
        "error {e4} at 1e-4 vs {e3} at 1e-3: not second order"
    );
}

#[test]
fn damping_rises_fast_on_a_bad_model_and_falls_slowly_on_a_good_one() {
    let model = panda();
    let sc = ReferenceScenario::new(model.clone(), 20);
    let mut settings = sc.settings.clone();
    settings.lm_damping = 0.01;
    settings.lm_damping_max = 1.0;
    let mut ocp = Ocp::new(model, sc.tasks.clone(), settings).unwrap();
    assert_eq!(ocp.lm_damping(), 0.01);
    assert!((ocp.adapt_lm_damping(2.0) - 0.04).abs() < 1e-15);
    assert!((ocp.adapt_lm_damping(f64::NAN) - 0.16).abs() < 1e-15);
    assert!(
        (ocp.adapt_lm_damping(0.5) - 0.16).abs() < 1e-15,
        "between 1/4 and 3/4: kept"
    );
    for _ in 0..10 {
        ocp.adapt_lm_damping(1.0);
    }
    assert_eq!(ocp.lm_damping(), 1.0, "capped at lm_damping_max");
    assert!((ocp.adapt_lm_damping(0.1) - 0.8).abs() < 1e-15);
    for _ in 0..100 {
        ocp.adapt_lm_damping(0.0);
    }
    assert_eq!(ocp.lm_damping(), 0.01, "floored at lm_damping");
    ocp.adapt_lm_damping(1.0);
    ocp.reset_lm_damping();
    assert_eq!(ocp.lm_damping(), 0.01);
}

#[test]
fn a_damping_ceiling_below_the_floor_is_refused() {
    let model = panda();
    let sc = ReferenceScenario::new(model.clone(), 20);
    let mut settings = sc.settings.clone();
    settings.lm_damping_max = settings.lm_damping / 2.0;
    match Ocp::new(model.clone(), sc.tasks.clone(), settings.clone()) {
        Err(OcpError::Settings(m)) => assert!(m.contains("lm_damping_max"), "{m}"),
        other => panic!("expected a settings error, got {:?}", other.map(|_| ())),
    }
    settings.lm_damping_max = f64::INFINITY;
    assert!(Ocp::new(model.clone(), sc.tasks.clone(), settings.clone()).is_err());
    // adaptive from zero would stay at zero
    settings.lm_damping = 0.0;
    settings.lm_damping_max = 1.0;
    match Ocp::new(model, sc.tasks.clone(), settings) {
        Err(OcpError::Settings(m)) => assert!(m.contains("lm_damping > 0"), "{m}"),
        other => panic!("expected a settings error, got {:?}", other.map(|_| ())),
    }
}
