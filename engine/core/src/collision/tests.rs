//! Distances against closed forms, row gradients against finite differences of parry's distances, and
//! the broad phase against brute force on random states and worlds.
use super::*;
use crate::model::{KinematicsData, RobotModel};
use nalgebra::{DVector, Isometry3, Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

fn panda() -> RobotModel {
    RobotModel::resolve(
        "panda-diffdrive",
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim/robots"),
    )
    .expect("shipped robot loads")
}

fn cuboid(center: [f64; 3], half: [f64; 3], yaw: f64) -> Solid {
    Solid {
        kind: SolidKind::Cuboid {
            half_extents: Vector3::from(half),
        },
        world_from_solid: Isometry3::from_parts(
            Point3::from(center).coords.into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        ),
    }
}

fn cylinder(center: [f64; 3], radius: f64, half_height: f64, tilt: f64) -> Solid {
    Solid {
        kind: SolidKind::Cylinder {
            radius,
            half_height,
        },
        world_from_solid: Isometry3::from_parts(
            Point3::from(center).coords.into(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt),
        ),
    }
}

fn sphere_at(p: [f64; 3], r: f64) -> PlacedShape {
    PlacedShape {
        a: Point3::from(p),
        b: Point3::from(p),
        radius: r,
    }
}

#[test]
fn signed_distances_match_closed_forms() {
    let table = cuboid([0.0, 0.0, 0.375], [0.6, 0.35, 0.375], 0.0);
    // a ball 0.2 m above the top
    let p = shape_solid(&sphere_at([0.1, 0.0, 0.85], 0.05), &table, 1.0).unwrap();
    assert!((p.distance - 0.05).abs() < 1e-9, "{p:?}");
    assert!((p.normal - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9);
    // penetrating: negative
    let p = shape_solid(&sphere_at([0.1, 0.0, 0.7], 0.1), &table, 1.0).unwrap();
    assert!((p.distance + 0.15).abs() < 1e-9, "{p:?}");
    // beyond max_distance: none
    assert!(shape_solid(&sphere_at([0.0, 0.0, 3.0], 0.1), &table, 0.5).is_none());
    // an upright cylinder: horizontal distance minus both radii
    let pillar = cylinder(
        [2.0, 0.0, 1.0],
        0.15,
        1.0,
        std::f64::consts::FRAC_PI_2 * 0.0,
    );
    let p = shape_solid(&sphere_at([1.0, 0.0, 0.3], 0.3), &pillar, 2.0).unwrap();
    assert!((p.distance - 0.55).abs() < 1e-6, "{p:?}");
    // two capsules side by side
    let a = PlacedShape {
        a: Point3::new(0.0, 0.0, 0.0),
        b: Point3::new(0.0, 0.0, 1.0),
        radius: 0.1,
    };
    let b = PlacedShape {
        a: Point3::new(0.5, -1.0, 0.5),
        b: Point3::new(0.5, 1.0, 0.5),
        radius: 0.05,
    };
    let p = shape_shape(&a, &b, 1.0).unwrap();
    assert!((p.distance - 0.35).abs() < 1e-9, "{p:?}");
    assert!((p.normal - Vector3::x()).norm() < 1e-9);
    assert!((p.point_on_robot - Point3::new(0.1, 0.0, 0.5)).norm() < 1e-9);
    assert!(shape_shape(&a, &b, 0.3).is_none());
    // crossing segments: the penetration depth of the capsules
    let c = PlacedShape {
        a: Point3::new(-1.0, 0.0, 0.5),
        b: Point3::new(1.0, 0.0, 0.5),
        radius: 0.05,
    };
    let p = shape_shape(&a, &c, 1.0).unwrap();
    assert!((p.distance + 0.15).abs() < 1e-6, "{p:?}");
    // two balls
    let p = shape_shape(
        &sphere_at([0.0; 3], 0.1),
        &sphere_at([0.0, 0.3, 0.4], 0.2),
        1.0,
    )
    .unwrap();
    assert!((p.distance - 0.2).abs() < 1e-12, "{p:?}");
}

/// The signed distance of `pair` at `x`, from scratch (parry, no broad phase, no linearisation).
fn distance_of(model: &RobotModel, obstacles: &Obstacles, pair: PairRef, x: &DVector<f64>) -> f64 {
    let mut kin = KinematicsData::new(model);
    model.forward_kinematics(&x.as_slice()[3..], &mut kin);
    let g = model.collision();
    let far = 1e3;
    match pair {
        PairRef::World { shape, solid } => shape_solid(
            &g.place(shape, x.as_slice(), &kin),
            &obstacles.solids()[solid],
            far,
        ),
        PairRef::Robot { a, b } => shape_shape(
            &g.place(a, x.as_slice(), &kin),
            &g.place(b, x.as_slice(), &kin),
            far,
        ),
    }
    .unwrap_or_else(|| panic!("no distance for {pair:?} at {x}"))
    .distance
}

/// A world with solids around and over the robot at the origin: a table in front, a tilted cylinder,
/// a shelf above the arm.
fn cluttered() -> Obstacles {
    Obstacles::new(vec![
        cuboid([0.9, 0.0, 0.35], [0.3, 0.4, 0.35], 0.3),
        cylinder([0.2, 0.7, 0.6], 0.1, 0.5, 0.4),
        cuboid([0.3, -0.2, 1.45], [0.4, 0.3, 0.05], -0.2),
    ])
}

fn random_state(model: &RobotModel, rng: &mut ChaCha8Rng) -> DVector<f64> {
    let mut x = model.default_state();
    x[0] = rng.gen_range(-0.2..0.2);
    x[1] = rng.gen_range(-0.2..0.2);
    x[2] = rng.gen_range(-0.5..0.5);
    for (j, joint) in model.arm_joints().iter().enumerate() {
        let q: f64 = x[3 + j] + rng.gen_range(-1.0..1.0);
        x[3 + j] = q.clamp(joint.lower, joint.upper);
    }
    x
}

#[test]
fn row_gradients_match_finite_differences() {
    let model = panda();
    let obstacles = cluttered();
    let g = model.collision();
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let mut kin = KinematicsData::new(&model);
    let mut rows = CollisionRows::new(model.nx(), 64);
    let (mut checked, mut self_checked, mut kinks) = (0, 0, 0);
    let (mut worst, mut worst_gjk) = (0.0f64, 0.0f64);
    for _ in 0..60 {
        let x = random_state(&model, &mut rng);
        model.forward_kinematics(&x.as_slice()[3..], &mut kin);
        let found: Vec<(PairRef, f64, DVector<f64>)> = rows
            .evaluate(&model, g, x.as_slice(), &kin, &obstacles, 0.3)
            .iter()
            .map(|r| (r.pair, r.distance, r.gradient.clone()))
            .collect();
        for (pair, d, grad) in found {
            assert!((distance_of(&model, &obstacles, pair, &x) - d).abs() < 1e-9);
            // closed forms (ball against a box, segment against segment) are exact; parry's GJK (a
            // capsule against a box, anything against a cylinder) stops at a relative gap of ~5e-8, which
            // leaves its witness normal ~1e-3 off
            let gjk = match pair {
                PairRef::World { shape, solid } => {
                    matches!(g.shapes[shape].kind, RobotShapeKind::Capsule { .. })
                        || matches!(obstacles.solids()[solid].kind, SolidKind::Cylinder { .. })
                }
                PairRef::Robot { .. } => false,
            };
            // a GJK distance is exact to ~1e-9 m: a step of 1e-4 keeps that noise below 1e-5; the closed
            // forms take a small step, so that a kink shows as one-sided differences that disagree
            let h = if gjk { 1e-4 } else { 1e-6 };
            let mut fd = DVector::zeros(model.nx());
            let mut kink = false;
            for i in 0..model.nx() {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[i] += h;
                xm[i] -= h;
                let (dp, dm) = (
                    distance_of(&model, &obstacles, pair, &xp),
                    distance_of(&model, &obstacles, pair, &xm),
                );
                fd[i] = (dp - dm) / (2.0 * h);
                // where the nearest features switch (parallel segments, an edge) the distance has a kink:
                // the one-sided differences disagree there
                kink |= ((dp - d) / h - (d - dm) / h).abs() > if gjk { 1e-2 } else { 1e-3 };
            }
            let err = (&fd - &grad).norm();
            if kink {
                kinks += 1;
                continue;
            }
            if gjk {
                worst_gjk = worst_gjk.max(err / grad.norm().max(1e-3));
            } else {
                worst = worst.max(err);
            }
            checked += 1;
            if matches!(pair, PairRef::Robot { .. }) {
                self_checked += 1;
            }
        }
    }
    assert!(
        checked > 100 && self_checked > 10,
        "{checked} rows ({self_checked} self)"
    );
    assert!(kinks * 20 < checked, "{kinks} of {checked} rows at a kink");
    assert!(
        worst < 1e-6,
        "worst gradient error of the closed forms {worst}"
    );
    assert!(
        worst_gjk < 5e-3,
        "worst relative gradient error through GJK {worst_gjk}"
    );
}

#[test]
fn broad_phase_never_drops_a_pair_within_the_activation_distance() {
    let model = panda();
    let g = model.collision();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut kin = KinematicsData::new(&model);
    let mut rows = CollisionRows::new(model.nx(), 8);
    let (mut near_pairs, mut culled) = (0, 0);
    for _ in 0..300 {
        let x = random_state(&model, &mut rng);
        let mut solids = Vec::new();
        for _ in 0..6 {
            let c = [
                rng.gen_range(-1.0..1.5),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(0.0..1.8),
            ];
            solids.push(if rng.gen_bool(0.5) {
                cuboid(
                    c,
                    [
                        rng.gen_range(0.02..0.5),
                        rng.gen_range(0.02..0.5),
                        rng.gen_range(0.02..0.5),
                    ],
                    rng.gen_range(-3.0..3.0),
                )
            } else {
                cylinder(
                    c,
                    rng.gen_range(0.02..0.3),
                    rng.gen_range(0.02..0.6),
                    rng.gen_range(-1.5..1.5),
                )
            });
        }
        let obstacles = Obstacles::new(solids);
        let activation: f64 = rng.gen_range(0.0..0.4);
        model.forward_kinematics(&x.as_slice()[3..], &mut kin);
        let kept: Vec<PairRef> = rows
            .broad_phase(g, x.as_slice(), &kin, &obstacles, activation)
            .to_vec();
        let all = (0..g.shapes.len())
            .flat_map(|shape| {
                (0..obstacles.len()).map(move |solid| PairRef::World { shape, solid })
            })
            .chain(g.self_pairs.iter().map(|&(a, b)| PairRef::Robot { a, b }));
        for pair in all {
            let d = distance_of(&model, &obstacles, pair, &x);
            if d <= activation {
                near_pairs += 1;
                assert!(
                    kept.contains(&pair),
                    "{pair:?} at {d} m <= {activation} m was culled"
                );
            } else if !kept.contains(&pair) {
                culled += 1;
            }
        }
    }
    assert!(
        near_pairs > 200,
        "only {near_pairs} pairs within the activation distance"
    );
    assert!(
        culled > near_pairs,
        "the broad phase culls little: {culled} pairs"
    );
}

#[test]
fn rows_are_bounded_and_the_closest_pairs() {
    let model = panda();
    let g = model.collision();
    let obstacles = cluttered();
    let mut kin = KinematicsData::new(&model);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut all = CollisionRows::new(model.nx(), 256);
    let mut few = CollisionRows::new(model.nx(), 3);
    for _ in 0..30 {
        let x = random_state(&model, &mut rng);
        model.forward_kinematics(&x.as_slice()[3..], &mut kin);
        let mut every: Vec<f64> = all
            .evaluate(&model, g, x.as_slice(), &kin, &obstacles, 0.5)
            .iter()
            .map(|r| r.distance)
            .collect();
        every.sort_by(f64::total_cmp);
        let mut kept: Vec<f64> = few
            .evaluate(&model, g, x.as_slice(), &kin, &obstacles, 0.5)
            .iter()
            .map(|r| r.distance)
            .collect();
        kept.sort_by(f64::total_cmp);
        assert_eq!(kept.len(), every.len().min(3));
        assert_eq!(kept, every[..kept.len()]);
    }
}

#[test]
fn self_pairs_skip_neighbours_and_allowed_pairs() {
    let model = panda();
    let g = model.collision();
    let name = |i: usize| g.shapes[i].link_name.as_str();
    let pairs: Vec<(&str, &str)> = g
        .self_pairs
        .iter()
        .map(|&(a, b)| (name(a), name(b)))
        .collect();
    // the forearm against the base, the hand against the upper arm
    assert!(pairs.contains(&("base_link", "panda_link5")), "{pairs:?}");
    assert!(pairs.contains(&("panda_link2", "panda_hand")), "{pairs:?}");
    // neighbours (one joint apart, or fixed together) never
    for (a, b) in [
        ("panda_link3", "panda_link4"),
        ("panda_link7", "panda_hand"),
        ("base_link", "panda_link1"),
    ] {
        assert!(
            !pairs.contains(&(a, b)) && !pairs.contains(&(b, a)),
            "{a} / {b}"
        );
    }
    // base against base never
    assert!(!pairs.iter().any(|(a, b)| a == b));
    let mut allowed = g.allowed_pairs.clone();
    allowed.push(["panda_link2".to_string(), "panda_hand".to_string()]);
    let moved: Vec<bool> = (0..model.n_frames())
        .map(|l| {
            let mut cur = l;
            while let Some(j) = model.tree().links[cur].parent_joint {
                if model
                    .arm_joints()
                    .iter()
                    .any(|a| a.name == model.tree().joints[j].name)
                {
                    return true;
                }
                cur = model.tree().joints[j].parent_link;
            }
            false
        })
        .collect();
    let fewer = self_pairs(model.tree(), &g.shapes, &moved, &allowed);
    assert_eq!(fewer.len() + 1, g.self_pairs.len());
}

/// A solid the stage lets the robot touch (`Obstacles::push_as(.., true)`, from `allow_contact`) has
/// no rows and no clearance for the base's and the hand's shapes, and keeps both for the arm's links.
#[test]
fn a_touchable_solid_constrains_only_the_arm() {
    let model = panda();
    let g = model.collision();
    let x = model.default_state();
    let mut kin = KinematicsData::new(&model);
    model.forward_kinematics(&x.as_slice()[3..], &mut kin);
    // a slab through the whole robot: every shape is inside it
    let slab = cuboid([0.0, 0.0, 0.5], [1.5, 1.5, 1.5], 0.0);
    let mut rows = CollisionRows::new(model.nx(), 256);
    let pairs_of = |obstacles: &Obstacles, rows: &mut CollisionRows| -> Vec<String> {
        let mut v: Vec<String> = rows
            .evaluate(&model, g, x.as_slice(), &kin, obstacles, 0.3)
            .iter()
            .filter_map(|r| match r.pair {
                PairRef::World { shape, .. } => Some(g.shapes[shape].link_name.clone()),
                PairRef::Robot { .. } => None,
            })
            .collect();
        v.sort();
        v.dedup();
        v
    };
    let mut hard = Obstacles::default();
    hard.push(slab.clone());
    let all = pairs_of(&hard, &mut rows);
    assert!(all.iter().any(|l| l == "base_link") && all.iter().any(|l| l == "panda_hand"));
    let mut touchable = Obstacles::default();
    touchable.push_as(slab, true);
    let arm = pairs_of(&touchable, &mut rows);
    assert!(!arm.is_empty(), "the arm's links keep their rows");
    assert!(
        arm.iter().all(|l| l != "base_link" && l != "panda_hand"),
        "{arm:?}"
    );
    let (d, pair) = rows.clearance(g, x.as_slice(), &kin, &touchable);
    assert!(d < 0.0, "an arm link is inside: {d}");
    match pair {
        Some(PairRef::World { shape, .. }) => assert!(!g.may_touch_allowed[shape]),
        other => panic!("{other:?}"),
    }
}
