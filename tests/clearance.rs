//! Collision clearance: the residuals' Jacobians against finite differences,
//! a plane the tool must stop at, self-collision at rest and folded, and
//! the reported minimum against a brute-force distance.

use engrave::config::{FixtureKeys, FixtureKind};
use engrave::part::{Pose, Units};
use engrave::pipeline::{Plan, PlanSettings, SolveSettings, build_problem, solve_plan};
use engrave::problem::{Other, Problem, Weights};
use engrave::progress::Silent;
use engrave::toolpath::Raster;
use nalgebra::SVector;
use rand::{Rng, SeedableRng, rngs::StdRng};

fn box_fixture(name: &str, centre: [f64; 3], size: [f64; 3]) -> FixtureKeys {
    FixtureKeys {
        name: name.into(),
        kind: FixtureKind::Box,
        size: Some(size),
        pose: Pose { x: centre[0], y: centre[1], z: centre[2], roll: 0.0, pitch: 0.1, yaw: 0.3 },
        normal: None,
        offset: None,
        file: None,
        units: Units::M,
    }
}

fn plane_fixture(name: &str, normal: [f64; 3], offset: f64) -> FixtureKeys {
    FixtureKeys {
        name: name.into(),
        kind: FixtureKind::Plane,
        size: None,
        pose: Pose::IDENTITY,
        normal: Some(normal),
        offset: Some(offset),
        file: None,
        units: Units::M,
    }
}

fn plan(raster: (u32, u32), fixtures: Vec<FixtureKeys>) -> Plan {
    let settings = PlanSettings {
        raster: Some(Raster { width: raster.0, height: raster.1 }),
        overscan: 4,
        fixtures,
        ..PlanSettings::sample()
    };
    Plan::new(settings, &Silent).expect("the sample plans")
}

fn problem(plan: &Plan, weights: &Weights) -> Problem<7> {
    build_problem::<7>(plan, weights).expect("the sample builds").0
}

/// The kinks of the hinge are at 0 and at the margin.
fn near_kink(d: f64, margin: f64) -> bool {
    d.abs() < 1e-6 || (d - margin).abs() < 1e-6
}

#[test]
fn every_clearance_residual_matches_finite_differences() {
    // A box beside the wrist and a tilted wall make world pairs active.
    let plan = plan(
        (8, 6),
        vec![box_fixture("clamp", [0.45, 0.1, 0.45], [0.1, 0.1, 0.1]), plane_fixture("wall", [0.3, 0.2, 1.0], 0.2)],
    );
    let problem = problem(&plan, &Weights::default());
    let clearance = problem.clearance.clone().expect("the FR3 has capsules");
    let mut rng = StdRng::seed_from_u64(20);
    let (h, tol) = (1e-6, 1e-5);
    let mut regions = [0usize; 3];
    let (mut checked, mut field_mismatch, mut field_checked) = (0, 0, 0);
    for trial in 0..300 {
        let q0 = SVector::<f64, 7>::from_fn(|j, _| problem.rest[j] + rng.random_range(-0.6..0.6));
        let body = problem.kin.body_state(&q0).1;
        let base = clearance.residuals(&body);
        let mut states = vec![None; clearance.pairs.len()];
        clearance.visit::<7, false>(&body, |_| f64::INFINITY, |s| states[s.pair] = Some(s.clearance));
        for j in 0..7 {
            let mut plus = q0;
            let mut minus = q0;
            plus[j] += h;
            minus[j] -= h;
            let rp = clearance.residuals(&problem.kin.body_state(&plus).1);
            let rm = clearance.residuals(&problem.kin.body_state(&minus).1);
            for (p, pair) in clearance.pairs.iter().enumerate() {
                let Some(d) = states[p] else { continue };
                if near_kink(d, pair.margin) {
                    continue;
                }
                let fd = (rp[p].0 - rm[p].0) / (2.0 * h);
                let analytic = base[p].1[j];
                let ok = (fd - analytic).abs() <= tol * (1.0 + analytic.abs()) * clearance.weight;
                let field = matches!(pair.other, Other::Obstacle(o) if clearance.obstacles[o].name == "part");
                let inside_box =
                    d < 0.0 && matches!(pair.other, Other::Obstacle(o) if clearance.obstacles[o].name == "clamp");
                if inside_box {
                    // Inside a box the deepest point of a segment lies where two faces are
                    // equally deep: the depth has a subgradient there, not a gradient.
                    continue;
                }
                if field {
                    // The part's distance field is piecewise trilinear: an argmin
                    // that switches samples inside the step is a genuine kink.
                    field_checked += 1;
                    field_mismatch += usize::from(!ok);
                } else {
                    assert!(
                        ok,
                        "trial {trial}, {}: joint {j}: fd {fd} vs {analytic} (d = {d})",
                        clearance.pair_name(p)
                    );
                }
                if j == 0 {
                    regions[if d < 0.0 {
                        0
                    } else if d < pair.margin {
                        1
                    } else {
                        2
                    }] += 1;
                }
                checked += 1;
            }
        }
    }
    assert!(regions.iter().all(|&r| r > 20), "every hinge region sampled: {regions:?}");
    assert!(field_checked > 100 && field_mismatch * 100 <= field_checked, "{field_mismatch} of {field_checked}");
    println!("checked {checked} derivatives, regions {regions:?}, field {field_mismatch}/{field_checked} at kinks");
}

#[test]
fn the_fr3_at_rest_and_along_the_sample_solution_is_clear_of_itself_and_folded_it_is_not() {
    let plan = plan((24, 18), Vec::new());
    let problem = problem(&plan, &Weights::default());
    let clearance = problem.clearance.clone().unwrap();
    let own = |q: &SVector<f64, 7>| {
        let body = problem.kin.body_state(q).1;
        let mut worst: Option<(f64, usize)> = None;
        clearance.visit::<7, false>(
            &body,
            |_| f64::INFINITY,
            |s| {
                if matches!(clearance.pairs[s.pair].other, Other::Capsule(_)) && worst.is_none_or(|w| s.clearance < w.0)
                {
                    worst = Some((s.clearance, s.pair));
                }
            },
        );
        worst.unwrap()
    };
    let (d, _) = own(&problem.rest);
    assert!(d > 0.02, "rest pose self clearance {d}");
    let mut settings = SolveSettings::default();
    settings.lm.iterations = 8;
    let solution = solve_plan(&plan, &settings, &Silent).unwrap();
    for qf in solution.q.chunks_exact(7) {
        let (d, pair) = own(&SVector::from_column_slice(qf));
        assert!(d >= clearance.pairs[pair].margin, "{} at {d}", clearance.pair_name(pair));
    }
    // Configurations anywhere in the joint ranges: some fold the arm onto itself.
    let mut rng = StdRng::seed_from_u64(3);
    let mut folded = 0;
    for _ in 0..2000 {
        let q = SVector::<f64, 7>::from_fn(|j, _| {
            let l = plan.chain.joints[j].limits;
            rng.random_range(l.lower..l.upper)
        });
        let (d, pair) = own(&q);
        if d < 0.0 {
            folded += 1;
            let name = clearance.pair_name(pair);
            let p = clearance.pairs[pair];
            let Other::Capsule(b) = p.other else { unreachable!() };
            let (ca, cb) = (&clearance.capsules[p.capsule], &clearance.capsules[b]);
            assert!(name == format!("{} vs {}", ca.link, cb.link), "{name}");
            // Brute force: the two capsules' axes sampled densely really come within the radii.
            let body = problem.kin.body_state(&q).1;
            let points = |c: &engrave::robot::Capsule| -> Vec<nalgebra::Point3<f64>> {
                let (a, b) = (body.point(c.frame, &c.a), body.point(c.frame, &c.b));
                (0..=200).map(|i| a + (b - a) * (i as f64 / 200.0)).collect()
            };
            let (pa, pb) = (points(ca), points(cb));
            let brute = pa.iter().flat_map(|x| pb.iter().map(move |y| (x - y).norm())).fold(f64::INFINITY, f64::min)
                - ca.radius
                - cb.radius;
            assert!((brute - d).abs() < 1e-3, "{name}: {d} against brute force {brute}");
        }
    }
    assert!(folded > 10, "{folded} folded configurations of 2000");
}

/// The smallest clearance of `pair_of` pairs over a solution's frames.
fn smallest(problem: &Problem<7>, q: &[f64], pair_of: impl Fn(&engrave::problem::Pair) -> bool) -> f64 {
    let clearance = problem.clearance.clone().unwrap();
    let mut least = f64::INFINITY;
    for qf in q.chunks_exact(7) {
        let body = problem.kin.body_state(&SVector::from_column_slice(qf)).1;
        clearance.visit::<7, false>(
            &body,
            |_| f64::INFINITY,
            |s| {
                if pair_of(&clearance.pairs[s.pair]) {
                    least = least.min(s.clearance);
                }
            },
        );
    }
    least
}

#[test]
fn a_plane_over_the_targets_stops_the_tool_head_at_the_margin() {
    // A plate 30 mm above the dome's highest target: the head (its capsule ends 20 mm above the tip) must go through it.
    let probe = plan((16, 12), Vec::new());
    let top = probe.toolpath.position.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
    let plate = plan((16, 12), vec![plane_fixture("plate", [0.0, 0.0, 1.0], top + 0.03)]);
    let head_vs_plate = |problem: &Problem<7>| {
        let c = problem.clearance.clone().unwrap();
        move |p: &engrave::problem::Pair| {
            c.capsules[p.capsule].tool && matches!(p.other, Other::Obstacle(o) if c.obstacles[o].name == "plate")
        }
    };
    let mut settings = SolveSettings::default();
    settings.lm.iterations = 60;
    settings.weights.collision = 0.0;
    let free = solve_plan(&plate, &settings, &Silent).unwrap();
    let problem = problem(&plate, &settings.weights);
    let through = smallest(&problem, &free.q, head_vs_plate(&problem));
    assert!(through < 0.0, "without the objective the head goes through the plate: {through}");
    // The hinge is quadratic inside the margin: where tracking pulls against it the head settles
    // inside the margin by about (2 m^2 e w_position^2 / w_collision^2)^(1/3): most of the margin
    // at the default weight (which must not trade tracking for margin elsewhere), 2 mm at 3e5.
    let margin = plate.settings.collision.margin_world;
    settings.weights.collision = Weights::default().collision;
    let kept = solve_plan(&plate, &settings, &Silent).unwrap();
    let held = smallest(&problem, &kept.q, head_vs_plate(&problem));
    assert!(held > 0.0, "at the default weight the head stays clear of the plate: {held}");
    // The stiff hinge settles slowly (the links through the infinite plate cost 3e12 at any
    // start): 60 iterations leave the head 4 mm short of the margin from one start, 120 do not.
    settings.weights.collision = 3e5;
    settings.lm.iterations = 120;
    let stiff = solve_plan(&plate, &settings, &Silent).unwrap();
    let held = smallest(&problem, &stiff.q, head_vs_plate(&problem));
    assert!((held - margin).abs() < 2e-3, "with a stiff hinge the head stops at the margin {margin}: {held}");
}

#[test]
fn the_reported_minimum_matches_a_brute_force_distance_to_the_mesh_the_clamp_and_the_arm() {
    use parry3d_f64::math::Vector as PVector;
    use parry3d_f64::query::PointQuery;
    use parry3d_f64::shape::TriMesh;
    let plan = plan((24, 18), engrave::config::sample_fixtures());
    let mut settings = SolveSettings::default();
    settings.lm.iterations = 8;
    let solution = solve_plan(&plan, &settings, &Silent).unwrap();
    let reported = solution.verdict.clearance.clone().expect("the sample checks clearance");
    let problem = problem(&plan, &Weights::default());
    let clearance = problem.clearance.clone().unwrap();
    // The part's own mesh in its frame, and the clamp box, queried directly.
    let mesh = engrave::part::Mesh::load(&engrave::config::sample_part()).unwrap();
    let vertices = mesh.vertices.iter().map(|p| PVector::new(p.x, p.y, p.z)).collect();
    let part = TriMesh::new(vertices, mesh.triangles.clone()).unwrap();
    let part_pose = plan.settings.pose.isometry();
    let clamp = &plan.settings.fixtures[0];
    let (clamp_pose, half) = (clamp.pose.isometry(), nalgebra::Vector3::from(clamp.size.unwrap()) * 0.5);
    let mut brute = f64::INFINITY;
    for qf in solution.q.chunks_exact(7) {
        let body = problem.kin.body_state(&SVector::from_column_slice(qf)).1;
        let points: Vec<Vec<nalgebra::Point3<f64>>> = clearance
            .capsules
            .iter()
            .map(|c| {
                let (a, b) = (body.point(c.frame, &c.a), body.point(c.frame, &c.b));
                let n = ((b - a).norm() / 1e-3).ceil().max(1.0) as usize;
                (0..=n).map(|i| a + (b - a) * (i as f64 / n as f64)).collect()
            })
            .collect();
        for pair in &clearance.pairs {
            let (c, pts) = (&clearance.capsules[pair.capsule], &points[pair.capsule]);
            let d = match pair.other {
                Other::Capsule(j) => {
                    let other = &points[j];
                    pts.iter().flat_map(|x| other.iter().map(move |y| (x - y).norm())).fold(f64::INFINITY, f64::min)
                        - clearance.capsules[j].radius
                }
                Other::Obstacle(o) if clearance.obstacles[o].name == "part" => pts
                    .iter()
                    .map(|p| {
                        let local = part_pose.inverse_transform_point(p);
                        part.distance_to_local_point(PVector::new(local.x, local.y, local.z), false)
                    })
                    .fold(f64::INFINITY, f64::min),
                Other::Obstacle(_) => pts
                    .iter()
                    .map(|p| engrave::part::box_distance(&clamp_pose.inverse_transform_point(p), &half).0)
                    .fold(f64::INFINITY, f64::min),
            };
            brute = brute.min(d - c.radius);
        }
    }
    let brute = brute.min(reported.cap_m);
    assert!(
        (reported.min_m - brute).abs() < 1e-3,
        "reported {} m, brute force {} m ({:?})",
        reported.min_m,
        brute,
        reported.pair
    );
    println!("reported {:.4} mm, brute force {:.4} mm ({:?})", 1e3 * reported.min_m, 1e3 * brute, reported.pair);
}

#[test]
fn the_levers_bound_how_far_every_capsule_moves() {
    let plan = plan((8, 6), vec![]);
    let body = engrave::robot::Body::new(&plan.chain, &[], 0.01).expect("the FR3's capsules");
    let kin = engrave::robot::Kinematics::<7>::new(&plan.chain).expect("seven joints");
    let mut rng = StdRng::seed_from_u64(21);
    let mut tightest = 0.0f64;
    for trial in 0..500 {
        let q0 = SVector::<f64, 7>::from_fn(|_, _| rng.random_range(-2.5..2.5));
        let scale = [1e-4, 1e-2, 0.3][trial % 3];
        let dq = SVector::<f64, 7>::from_fn(|_, _| rng.random_range(-scale..scale));
        let bound: f64 = body.levers.iter().zip(dq.iter()).map(|(l, d)| l * d.abs()).sum();
        let (f0, f1) = (kin.body_state(&q0).1, kin.body_state(&(q0 + dq)).1);
        for c in &body.capsules {
            for s in [0.0, 0.3, 1.0] {
                let local = c.a + (c.b - c.a) * s;
                let moved = (f1.point(c.frame, &local) - f0.point(c.frame, &local)).norm();
                assert!(moved <= bound * (1.0 + 1e-9) + 1e-15, "{} moved {moved} > bound {bound}", c.link);
                tightest = tightest.max(moved / bound);
            }
        }
    }
    // A bound that is never approached would skip nothing.
    assert!(tightest > 0.3, "the levers are loose: at most {tightest} of the bound is used");
}

#[test]
fn a_frame_the_memo_calls_clear_has_no_pair_inside_its_margin() {
    let plan = plan((8, 6), vec![box_fixture("clamp", [0.45, 0.1, 0.45], [0.1, 0.1, 0.1])]);
    let problem = problem(&plan, &Weights::default());
    let clearance = problem.clearance.clone().expect("the FR3 has capsules");
    let mut settings = SolveSettings::default();
    settings.lm.iterations = 4;
    let solution = solve_plan(&plan, &settings, &Silent).unwrap();
    let mut rng = StdRng::seed_from_u64(22);
    let (mut skipped, mut evaluated) = (0, 0);
    for trial in 0..400 {
        let index = trial % problem.frames();
        let spread = [0.0, 0.05, 0.3][trial % 3];
        let q0 = SVector::<f64, 7>::from_column_slice(&solution.q[index * 7..index * 7 + 7])
            + SVector::<f64, 7>::from_fn(|_, _| rng.random_range(-spread..=spread));
        problem.frame_cost(index, &q0);
        for scale in [1e-5, 1e-4, 1e-3, 3e-3, 1e-2] {
            let q = q0 + SVector::<f64, 7>::from_fn(|_, _| rng.random_range(-scale..scale));
            if !clearance.surely_clear(index, q.as_slice()) {
                evaluated += 1;
                continue;
            }
            skipped += 1;
            let body = problem.kin.body_state(&q).1;
            clearance.visit::<7, false>(
                &body,
                |p| p.margin,
                |s| panic!("skipped, yet {} is {} m inside its margin", clearance.pair_name(s.pair), s.clearance),
            );
            assert_eq!(clearance.cost(&body).0, 0.0);
        }
    }
    assert!(skipped > 200 && evaluated > 200, "both sides were tried: {skipped} skipped, {evaluated} evaluated");
}

/// The 96x76 sample with a clamp on its table beside the dome's +y edge,
/// where the flange turns at the rows' right ends (at this raster: the
/// sample's own clamp sits where the 1152x912 program turns).
#[test]
fn a_clamp_the_arm_would_hit_is_kept_at_its_margin_while_the_tool_tracks() {
    let settings = PlanSettings {
        raster: Some(Raster { width: 96, height: 76 }),
        overscan: 16,
        fixtures: vec![FixtureKeys {
            pose: Pose { x: 0.45, y: 0.36, z: 0.22, roll: 0.0, pitch: 0.0, yaw: 0.0 },
            ..box_fixture("clamp", [0.0; 3], [0.06, 0.10, 0.12])
        }],
        ..PlanSettings::sample()
    };
    let plan = Plan::new(settings, &Silent).expect("the sample plans");
    let solve = |collision: f64| {
        let mut settings = SolveSettings::default();
        settings.weights.collision = collision;
        let solution = solve_plan(&plan, &settings, &Silent).unwrap();
        (solution.verdict.clearance.clone().expect("the sample checks clearance"), solution.verdict.tracking.clone())
    };
    let (free, tracking) = solve(0.0);
    assert!(tracking.ok, "{tracking:?}");
    assert!(free.min_m < -0.002 && free.pair.as_deref() == Some("fr3_link7 vs fixture 'clamp'"), "{}", free.line());
    let (kept, tracking) = solve(Weights::default().collision);
    assert!(tracking.ok, "{tracking:?}");
    assert!(kept.ok && kept.inside_m <= 0.001, "{}", kept.line());
}

/// The verdict skips pairs that cannot change a frame's figures: it must
/// give what visiting every pair to the cap gives, on a solution and on
/// configurations anywhere in the joint ranges (folded, colliding).
#[test]
fn the_verdict_is_what_every_pair_to_the_cap_gives() {
    use engrave::pipeline::{CLEARANCE_CAP_M, ClearanceVerdict};
    let plan = plan((24, 18), engrave::config::sample_fixtures());
    let mut settings = SolveSettings::default();
    settings.lm.iterations = 8;
    let solution = solve_plan(&plan, &settings, &Silent).unwrap();
    let mut rng = StdRng::seed_from_u64(11);
    let anywhere: Vec<f64> = (0..plan.frames())
        .flat_map(|_| {
            let l: Vec<_> = plan.chain.joints.iter().map(|j| j.limits).collect();
            (0..7).map(|j| rng.random_range(l[j].lower..l[j].upper)).collect::<Vec<_>>()
        })
        .collect();
    let sample = problem(&plan, &Weights::default());
    // Wide margins: a pair deep in its margin need not be the closest one.
    let mut settings = plan.settings.clone();
    (settings.collision.margin_world, settings.collision.margin_self) = (0.02, 0.09);
    let wide = problem(&Plan::new(settings, &Silent).unwrap(), &Weights::default());
    let cases =
        [("solution", &sample, &solution.q), ("anywhere", &sample, &anywhere), ("wide margins", &wide, &solution.q)];
    for (name, problem, q) in cases {
        let clearance = problem.clearance.clone().unwrap();
        let verdict = ClearanceVerdict::of(&problem.kin, &clearance, q, &plan.toolpath.map);
        let (mut min, mut pair, mut deepest, mut deepest_pair) = (CLEARANCE_CAP_M, None, 0.0, None);
        let (mut below_margin, mut colliding, mut map) = (0, 0, Vec::new());
        for qf in q.chunks_exact(7) {
            let body = problem.kin.body_state(&SVector::from_column_slice(qf)).1;
            let (mut fmin, mut fpair, mut finside, mut fmap) = (CLEARANCE_CAP_M, None, (0.0, None), CLEARANCE_CAP_M);
            clearance.visit::<7, false>(
                &body,
                |_| CLEARANCE_CAP_M,
                |s| {
                    let p = &clearance.pairs[s.pair];
                    if s.clearance < fmin {
                        (fmin, fpair) = (s.clearance, Some(s.pair));
                    }
                    if p.margin - s.clearance > finside.0 {
                        finside = (p.margin - s.clearance, Some(s.pair));
                    }
                    if !clearance.works_at_part(p) || s.clearance < p.margin {
                        fmap = fmap.min(s.clearance);
                    }
                },
            );
            if fmin < min {
                (min, pair) = (fmin, fpair);
            }
            if finside.0 > deepest {
                (deepest, deepest_pair) = finside;
            }
            below_margin += finside.1.is_some() as usize;
            colliding += (fmin < 0.0) as usize;
            map.push(fmap);
        }
        assert_eq!(verdict.min_m, min, "{name}");
        assert_eq!(verdict.pair, pair.map(|p| clearance.pair_name(p)), "{name}");
        assert_eq!(verdict.inside_m, deepest, "{name}");
        assert_eq!(verdict.inside_pair, deepest_pair.map(|p| clearance.pair_name(p)), "{name}");
        assert_eq!((verdict.frames_below_margin, verdict.frames_colliding), (below_margin, colliding), "{name}");
        assert_eq!(verdict.per_frame, map, "{name}");
        println!("{name}: min {:.1} mm, {colliding} frames colliding, {below_margin} inside a margin", 1e3 * min);
    }
}
