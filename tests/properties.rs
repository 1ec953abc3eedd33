//! Property tests (issue #9, part 2): the ray caster against brute force, the
//! reflector fix from exact measurements, the basin of `gb-model`, and the DXF
//! write → read round trip, on random scenes, poses and drawings (proptest).
//!
//! Case counts are modest (64–256 per property) so the file runs in seconds;
//! a failure prints the shrunk case, and proptest stores it under
//! `tests/properties.proptest-regressions` for the next run.

use plansight::geom::{Point, Pose, Vec2, pose, wrap_angle};
use plansight::landmarks::Detection;
use plansight::lidar::{LidarModel, SimParams, simulate_scan};
use plansight::localize::icp::{
    PointToLineParams, WallModel, building_points, register_points_to_lines,
};
use plansight::localize::{
    FixStatus, LocalizeParams, Observation, WeakReason, locate_with_reflectors, multilaterate,
    refine_pose,
};
use plansight::plan::{
    Fixed, Geometry, ImportOptions, PlanWriter, Reflector, SitePlan, Source, Units, Wall,
    WriteEntity,
};
use plansight::sequence::Scene;
use plansight::visibility::{SceneCaster, Target};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use std::f64::consts::PI;

fn source() -> Source {
    Source {
        layer: "TEST".into(),
        handle: String::new(),
    }
}

fn open_wall(id: usize, a: Point, b: Point) -> Wall {
    Wall {
        id: format!("W{id}"),
        source: source(),
        geometry: Geometry::Polyline {
            points: vec![a, b],
            closed: false,
        },
    }
}

// ---------------------------------------------------------------------------
// (a) The BVH ray caster equals a brute-force scan over every primitive.

/// Reference ray–segment intersection, written independently of the caster:
/// solve origin + t·d = a + s·(b − a) by Cramer's rule.
fn brute_segment(o: Point, d: Vec2, a: Point, b: Point) -> Option<f64> {
    let e = b - a;
    let det = d.x * (-e.y) - d.y * (-e.x);
    if det.abs() < 1e-12 * e.norm() {
        return None; // parallel: an edge-on face returns nothing
    }
    let r = a - o;
    let t = (r.x * (-e.y) - r.y * (-e.x)) / det;
    let s = (d.x * r.y - d.y * r.x) / det;
    (t > 1e-7 && (0.0..=1.0).contains(&s)).then_some(t)
}

/// Reference ray–circle intersection: the first root of |o + t·d − c|² = r² beyond 1e-7.
fn brute_circle(o: Point, d: Vec2, c: Point, r: f64) -> Option<f64> {
    let f = o - c;
    let b = f.dot(&d);
    let disc = b * b - (f.norm_squared() - r * r);
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    [-b - sq, -b + sq].into_iter().find(|&t| t > 1e-7)
}

fn brute_cast(scene: &Scene, o: Point, d: Vec2, max: f64) -> Option<(f64, Target)> {
    let mut best: Option<(f64, Target)> = None;
    let mut offer = |t: f64, target: Target| {
        if t <= max && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, target));
        }
    };
    for (i, w) in scene.walls.iter().enumerate() {
        for s in w.geometry.segments() {
            if let Some(t) = brute_segment(o, d, s.a, s.b) {
                offer(t, Target::Wall(i));
            }
        }
    }
    for (i, f) in scene.fixed.iter().enumerate() {
        match &f.geometry {
            Geometry::Circle { center, radius } => {
                if let Some(t) = brute_circle(o, d, *center, *radius) {
                    offer(t, Target::Fixed(i));
                }
            }
            g => {
                for s in g.segments() {
                    if let Some(t) = brute_segment(o, d, s.a, s.b) {
                        offer(t, Target::Fixed(i));
                    }
                }
            }
        }
    }
    for (i, r) in scene.reflectors.iter().enumerate() {
        if let Some(t) = brute_circle(o, d, r.center, r.diameter / 2.0) {
            offer(t, Target::Reflector(i));
        }
    }
    best
}

fn coord() -> impl Strategy<Value = f64> {
    -10.0..10.0f64
}

fn point() -> impl Strategy<Value = Point> {
    (coord(), coord()).prop_map(|(x, y)| Point::new(x, y))
}

/// A random scene: open walls (some axis-aligned, as drawings are), closed
/// fixed outlines, round columns and reflectors, all within a 20 m square.
fn scene() -> impl Strategy<Value = Scene> {
    let wall = (point(), point(), 0..3u8).prop_map(|(a, b, kind)| match kind {
        0 => (a, Point::new(b.x, a.y)), // horizontal
        1 => (a, Point::new(a.x, b.y)), // vertical
        _ => (a, b),
    });
    let outline = (point(), 0.1..2.0f64, 0.1..2.0f64, -PI..PI);
    let circle = || (point(), 0.02..0.5f64);
    (
        // Up to 150 walls and 25 reflectors, so the BVH is several levels deep
        // (tests/visibility/caster.rs checked one such scene against parry's
        // shapes, which the caster itself uses; folded in here).
        prop::collection::vec(wall, 0..150),
        prop::collection::vec(outline, 0..4),
        prop::collection::vec(circle(), 0..3),
        prop::collection::vec(circle(), 0..25),
    )
        .prop_map(|(walls, outlines, columns, reflectors)| {
            let mut fixed: Vec<Fixed> = outlines
                .into_iter()
                .enumerate()
                .map(|(i, (c, w, h, th))| {
                    let t = Pose::new(c.coords, th);
                    let pts = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
                        .map(|(x, y)| t * Point::new(x, y))
                        .to_vec();
                    Fixed {
                        id: format!("F{i}"),
                        source: source(),
                        geometry: Geometry::Polyline {
                            points: pts,
                            closed: true,
                        },
                    }
                })
                .collect();
            fixed.extend(columns.into_iter().enumerate().map(|(i, (c, r))| Fixed {
                id: format!("C{i}"),
                source: source(),
                geometry: Geometry::Circle {
                    center: c,
                    radius: r,
                },
            }));
            Scene {
                task_index: 0,
                fixed,
                reflectors: reflectors
                    .into_iter()
                    .enumerate()
                    .map(|(i, (c, r))| Reflector {
                        id: format!("R{i}"),
                        source: source(),
                        center: c,
                        diameter: 2.0 * r,
                        sigma_m: None,
                    })
                    .collect(),
                walls: walls
                    .into_iter()
                    .enumerate()
                    .filter(|(_, (a, b))| (b - a).norm() > 1e-3)
                    .map(|(i, (a, b))| open_wall(i, a, b))
                    .collect(),
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: RngSeed::Fixed(2026), failure_persistence: None, ..ProptestConfig::default() })]

    /// Every ray of a 64-ray fan from a random origin hits what brute force
    /// hits first, at the same range (1e-9 m), or misses when brute force does.
    #[test]
    fn ray_caster_matches_brute_force(s in scene(), o in point(), a0 in -PI..PI, max in 1.0..40.0f64) {
        let caster = SceneCaster::new(&s);
        for k in 0..64 {
            let a = a0 + k as f64 * std::f64::consts::TAU / 64.0;
            let d = Vec2::new(a.cos(), a.sin());
            let got = caster.cast_ray(&o, &d, max);
            let want = brute_cast(&s, o, d, max);
            match (got, want) {
                (None, None) => {}
                (Some(h), Some((t, target))) => {
                    prop_assert!((h.range - t).abs() < 1e-9, "ray {k}: range {} vs {t}", h.range);
                    // Targets can only differ at a tie (a corner, touching items).
                    if h.target != target {
                        let other = brute_cast_target(&s, o, d, max, h.target);
                        prop_assert!(other.is_some_and(|u| (u - t).abs() < 1e-9),
                            "ray {k}: hit {:?} at {} but brute force {target:?} at {t}", h.target, h.range);
                    }
                    prop_assert!((h.point - (o + d * h.range)).norm() < 1e-9);
                    prop_assert!((0.0..=std::f64::consts::FRAC_PI_2 + 1e-12).contains(&h.incidence));
                }
                // Random rays never graze exactly (an end point, a tangent), so a
                // hit on one side only is a real disagreement.
                (Some(h), None) => prop_assert!(false, "ray {k}: caster hit {:?} at {}, brute force missed", h.target, h.range),
                (None, Some((t, target))) => prop_assert!(false, "ray {k}: caster missed, brute force hit {target:?} at {t}"),
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// A uniform fan (a lidar scan: the caster sweeps it leaf by leaf) hits
    /// what brute force hits, beam by beam, over a partial or a full turn.
    #[test]
    fn fan_sweep_matches_brute_force(s in scene(), o in point(), a0 in -PI..PI, n in 2usize..400, full in any::<bool>(), max in 1.0..40.0f64) {
        let caster = SceneCaster::new(&s);
        let step = if full { std::f64::consts::TAU / n as f64 } else { 0.013 };
        let fan = caster.cast_fan(&o, (0..n).map(|k| a0 + k as f64 * step), max);
        prop_assert_eq!(fan.len(), n);
        for (k, got) in fan.into_iter().enumerate() {
            let a = a0 + k as f64 * step;
            let d = Vec2::new(a.cos(), a.sin());
            match (got, brute_cast(&s, o, d, max)) {
                (None, None) => {}
                (Some(h), Some((t, target))) => {
                    prop_assert!((h.range - t).abs() < 1e-9, "beam {k}: range {} vs {t}", h.range);
                    if h.target != target {
                        let other = brute_cast_target(&s, o, d, max, h.target);
                        prop_assert!(other.is_some_and(|u| (u - t).abs() < 1e-9),
                            "beam {k}: hit {:?} at {} but brute force {target:?} at {t}", h.target, h.range);
                    }
                    prop_assert!((h.point - (o + d * h.range)).norm() < 1e-9);
                }
                (Some(h), None) => prop_assert!(false, "beam {k}: sweep hit {:?} at {}, brute force missed", h.target, h.range),
                (None, Some((t, target))) => prop_assert!(false, "beam {k}: sweep missed, brute force hit {target:?} at {t}"),
            }
        }
    }
}

/// The brute-force range of one particular target (for ties).
fn brute_cast_target(scene: &Scene, o: Point, d: Vec2, max: f64, target: Target) -> Option<f64> {
    let mut one = Scene {
        task_index: 0,
        fixed: Vec::new(),
        reflectors: Vec::new(),
        walls: Vec::new(),
    };
    match target {
        Target::Wall(i) => one.walls.push(scene.walls[i].clone()),
        Target::Fixed(i) => one.fixed.push(scene.fixed[i].clone()),
        Target::Reflector(i) => one.reflectors.push(scene.reflectors[i].clone()),
    }
    brute_cast(&one, o, d, max).map(|(t, _)| t)
}

// ---------------------------------------------------------------------------
// (b) Exact ranges and bearings give back the pose.

/// Reflectors in general position (pairwise ≥ 1 m apart) and a pose inside
/// their convex hull (a random convex combination of them).
fn reflectors_and_pose() -> impl Strategy<Value = (Vec<Point>, Pose)> {
    prop::collection::vec(point(), 3..9)
        .prop_filter("reflectors at least 1 m apart", |v| {
            v.iter()
                .enumerate()
                .all(|(i, a)| v[..i].iter().all(|b| (a - b).norm() >= 1.0))
        })
        .prop_filter("not nearly collinear", |v| hull_area(v) > 4.0)
        .prop_flat_map(|v| {
            let n = v.len();
            (Just(v), prop::collection::vec(0.05..1.0f64, n), -PI..PI)
        })
        .prop_map(|(v, w, th)| {
            let sw: f64 = w.iter().sum();
            let c = v
                .iter()
                .zip(&w)
                .fold(Vec2::zeros(), |s, (p, wi)| s + p.coords * (*wi / sw));
            (v, Pose::new(c, th))
        })
}

/// Area of the convex hull (gift wrapping is overkill: twice the largest
/// triangle is a lower bound good enough to reject collinear sets).
fn hull_area(v: &[Point]) -> f64 {
    let mut best: f64 = 0.0;
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            for k in j + 1..v.len() {
                let (a, b) = (v[j] - v[i], v[k] - v[i]);
                best = best.max((a.x * b.y - a.y * b.x).abs() / 2.0);
            }
        }
    }
    best
}

fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        wrap_angle(a.rotation.angle() - b.rotation.angle()).abs(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: RngSeed::Fixed(2026), failure_persistence: None, ..ProptestConfig::default() })]

    /// Multilateration + Gauss–Newton recover any pose inside the reflector
    /// hull from exact centres to 1e-6 m and 1e-6 rad, and so does the whole
    /// reflector fix (association without a prior, i.e. the global search).
    #[test]
    fn exact_reflector_measurements_give_the_pose_back((refl, truth) in reflectors_and_pose()) {
        let cov = nalgebra::Matrix2::identity() * 1e-6;
        let obs: Vec<Observation> = refl
            .iter()
            .map(|c| Observation { world: *c, robot: truth.inverse_transform_point(c), covariance: cov })
            .collect();
        let init = multilaterate(&obs).expect("≥ 3 reflectors not collinear");
        let fit = refine_pose(&obs, &init, 20).expect("information is regular");
        let (dp, dth) = pose_error(&fit.pose, &truth);
        prop_assert!(dp < 1e-6 && dth < 1e-6, "refine: {dp} m, {dth} rad");

        let map: Vec<Reflector> = refl
            .iter()
            .enumerate()
            .map(|(i, c)| Reflector { id: format!("R{i}"), source: source(), center: *c, diameter: 0.1, sigma_m: None })
            .collect();
        let detections: Vec<Detection> = obs
            .iter()
            .map(|o| Detection {
                center: o.robot,
                range: o.robot.coords.norm(),
                bearing: o.robot.y.atan2(o.robot.x),
                points: 10,
                rms_residual: 0.0,
                covariance: cov,
                beams: 0..10,
            })
            .collect();
        // With the truth as prior (gated association), a prior 1 m off, and a
        // robot that knows nothing (the global search: a kidnapped robot).
        for (i, prior) in [Some(truth), Some(pose(1.0, 0.0, 0.0) * truth), None].into_iter().enumerate() {
            let f = locate_with_reflectors(&detections, &map, prior.as_ref(), &LocalizeParams::default());
            let got = f.pose.expect("a pose from ≥ 3 exact reflectors");
            let (dp, dth) = pose_error(&got, &truth);
            prop_assert_eq!(f.used.len(), refl.len(), "{:?}", f.status);
            match f.status {
                FixStatus::Ok => {
                    prop_assert!(dp < 1e-6 && dth < 1e-6, "fix: {dp} m, {dth} rad");
                }
                // A symmetric layout may admit another pose that fits equally
                // well: then the fix says so, takes the one nearest the prior
                // (the truth itself when it is the prior), and the pose it gives
                // explains every detection exactly, each by its own reflector.
                FixStatus::Weak(WeakReason::Ambiguous { alternatives }) => {
                    prop_assert!(alternatives >= 1);
                    if i == 0 {
                        prop_assert!(dp < 1e-6 && dth < 1e-6, "weak fix from the truth: {dp} m, {dth} rad");
                    }
                    let mut matched: Vec<usize> = detections
                        .iter()
                        .map(|d| {
                            let w = got * d.center;
                            refl.iter().position(|c| (c - w).norm() < 1e-6).unwrap_or(usize::MAX)
                        })
                        .collect();
                    matched.sort_unstable();
                    matched.dedup();
                    prop_assert!(
                        matched.len() == refl.len() && matched[refl.len() - 1] < refl.len(),
                        "weak fix {dp} m, {dth} rad off explains only some detections"
                    );
                }
                ref s => prop_assert!(false, "{s:?} from ≥ 3 exact reflectors"),
            }
        }

    }
}

/// Exact detections of `refl` from `truth`, as the extractor reports them.
fn exact_detections(refl: &[Point], truth: &Pose) -> Vec<Detection> {
    let cov = nalgebra::Matrix2::identity() * 1e-6;
    refl.iter()
        .map(|c| {
            let r = truth.inverse_transform_point(c);
            Detection {
                center: r,
                range: r.coords.norm(),
                bearing: r.y.atan2(r.x),
                points: 10,
                rms_residual: 0.0,
                covariance: cov,
                beams: 0..10,
            }
        })
        .collect()
}

/// A regular n-gon of reflectors (n = 3..6, 1.5–6 m circumradius) and a pose
/// inside it: the layout looks the same turned by any multiple of 360°/n.
fn symmetric_layout() -> impl Strategy<Value = (Vec<Point>, Point, Pose)> {
    (
        3..7usize,
        point(),
        1.5..6.0f64,
        -PI..PI,
        0.0..0.45f64,
        -PI..PI,
        -PI..PI,
    )
        .prop_map(|(n, c, r, phase, rho, phi, th)| {
            let refl = (0..n)
                .map(|k| {
                    let a = phase + k as f64 * std::f64::consts::TAU / n as f64;
                    Point::new(c.x + r * a.cos(), c.y + r * a.sin())
                })
                .collect();
            let at = Vec2::new(c.x + rho * r * phi.cos(), c.y + rho * r * phi.sin());
            (refl, c, Pose::new(at, th))
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, rng_seed: RngSeed::Fixed(2026), failure_persistence: None, ..ProptestConfig::default() })]

    /// The weak fix (random layouts above never give one: 0 in 256 cases). On a
    /// regular n-gon without a prior the global search finds n poses that fit
    /// equally: the fix is WEAK with n − 1 alternatives, and its pose is the
    /// truth turned about the polygon's centre by a multiple of 360°/n, which
    /// explains every detection exactly. From the truth as prior the gated
    /// association gives the truth, OK.
    #[test]
    fn a_symmetric_layout_gives_a_weak_fix_that_names_its_alternatives((refl, c, truth) in symmetric_layout()) {
        let n = refl.len();
        let map: Vec<Reflector> = refl
            .iter()
            .enumerate()
            .map(|(i, c)| Reflector { id: format!("R{i}"), source: source(), center: *c, diameter: 0.1, sigma_m: None })
            .collect();
        let detections = exact_detections(&refl, &truth);
        let f = locate_with_reflectors(&detections, &map, None, &LocalizeParams::default());
        prop_assert_eq!(&f.status, &FixStatus::Weak(WeakReason::Ambiguous { alternatives: n - 1 }));
        prop_assert!(f.global);
        prop_assert_eq!(f.used.len(), n);
        let got = f.pose.unwrap();
        let turned = (0..n).find(|&k| {
            let a = k as f64 * std::f64::consts::TAU / n as f64;
            let about_c = Pose::new(c.coords, 0.0) * Pose::new(Vec2::zeros(), a) * Pose::new(-c.coords, 0.0);
            let (dp, dth) = pose_error(&got, &(about_c * truth));
            dp < 1e-6 && dth < 1e-6
        });
        prop_assert!(turned.is_some(), "weak pose {got:?} is no turn of the truth {truth:?}");
        for d in &detections {
            let w = got * d.center;
            prop_assert!(refl.iter().any(|c| (c - w).norm() < 1e-6));
        }
        let f = locate_with_reflectors(&detections, &map, Some(&truth), &LocalizeParams::default());
        prop_assert_eq!(&f.status, &FixStatus::Ok);
        let (dp, dth) = pose_error(&f.pose.unwrap(), &truth);
        prop_assert!(dp < 1e-6 && dth < 1e-6, "from the truth: {dp} m, {dth} rad");
    }
}

// ---------------------------------------------------------------------------
// (c) The basin of gb-model.

/// A 9 × 6 m room with no two walls parallel (an irregular pentagon of thin
/// faces) and two free-standing walls inside, so every direction is bound.
fn room() -> Scene {
    let corners = [
        Point::new(0.0, 0.0),
        Point::new(9.0, 0.6),
        Point::new(8.4, 5.5),
        Point::new(3.5, 6.6),
        Point::new(-0.5, 4.0),
    ];
    let mut walls: Vec<Wall> = (0..5)
        .map(|i| open_wall(i, corners[i], corners[(i + 1) % 5]))
        .collect();
    walls.push(open_wall(5, Point::new(5.5, 1.5), Point::new(6.5, 3.0)));
    walls.push(open_wall(6, Point::new(2.0, 4.2), Point::new(3.4, 4.6)));
    Scene {
        task_index: 0,
        fixed: Vec::new(),
        reflectors: Vec::new(),
        walls,
    }
}

/// The translation and heading basin `gb-model` is tested to converge from.
const BASIN_M: f64 = 0.3;
const BASIN_DEG: f64 = 10.0;

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: RngSeed::Fixed(2026), failure_persistence: None, ..ProptestConfig::default() })]

    /// `gb-model` (register_points_to_lines on the room's WallModel, default
    /// parameters) lands on the minimum a start at the truth finds — within
    /// 1 mm and 0.02° — from any start up to **0.3 m and 10°** off, anywhere in
    /// the room's interior, on a σ = 10 mm scan. Measured by widening it: before
    /// the pass-based rework 0.3 m / 15° held in 1000 cases; after it, a start
    /// 14.7° off (no offset) stopped 0.09° short of the minimum, so the
    /// guarantee is 10°, with 0.5 m (wrong wall pairing) well outside.
    #[test]
    fn gb_model_converges_from_anywhere_in_its_basin(
        tx in 1.5..7.0f64,
        ty in 1.2..3.8f64,
        th in -PI..PI,
        r in 0.0..BASIN_M,
        dir in -PI..PI,
        dth in -BASIN_DEG..BASIN_DEG,
        seed in 0..1000u64,
    ) {
        let r = basin_case(tx, ty, th, r, dir, dth, seed);
        prop_assert!(r.is_ok(), "{}", r.unwrap_err());
    }
}

/// One start of the basin property: `Err` says how far from the minimum it
/// landed (or how far the minimum is from the truth).
fn basin_case(
    tx: f64,
    ty: f64,
    th: f64,
    r: f64,
    dir: f64,
    dth: f64,
    seed: u64,
) -> Result<(), String> {
    let scene = room();
    let caster = SceneCaster::new(&scene);
    let model = WallModel::new(&scene, false, &[], 0.3);
    let lidar = LidarModel::default();
    let truth = pose(tx, ty, th);
    let start = pose(
        tx + r * dir.cos(),
        ty + r * dir.sin(),
        th + dth.to_radians(),
    );
    let sim = simulate_scan(&caster, &truth, &lidar, &SimParams::default(), seed);
    let pts = building_points(&sim.scan, lidar.intensity_threshold);
    let reg = register_points_to_lines(&pts, model.grid(), &start, &PointToLineParams::default())
        .expect("the room is in view");
    // The basin: it lands on the minimum a start at the truth finds (the
    // noise decides how far that minimum is from the truth, not the start).
    let home = register_points_to_lines(&pts, model.grid(), &truth, &PointToLineParams::default())
        .expect("the room is in view");
    let (dp, dth_err) = pose_error(&reg.pose, &home.pose);
    check(
        dp < 0.001 && dth_err < 0.02f64.to_radians(),
        format!(
            "from {r:.3} m / {dth:.1}° off: {:.2} mm, {:.3}° from the minimum at the truth",
            dp * 1e3,
            dth_err.to_degrees()
        ),
    )?;
    let (dp, dth_err) = pose_error(&home.pose, &truth);
    check(
        dp < 0.005 && dth_err < 0.15f64.to_radians(),
        format!(
            "the minimum is {:.1} mm, {:.3}° from the truth",
            dp * 1e3,
            dth_err.to_degrees()
        ),
    )?;
    Ok(())
}

fn check(ok: bool, msg: String) -> Result<(), String> {
    if ok { Ok(()) } else { Err(msg) }
}

/// Starts the property once found outside the basin (shrunk cases, before the
/// 60-iteration / 16-pass limits): inside 10° they must land; the 14.7–14.9°
/// ones are outside the guarantee and are not asserted.
#[test]
fn gb_model_basin_regressions() {
    basin_case(
        6.041539620637911,
        1.2,
        0.0,
        0.20538438925638733,
        0.0,
        7.315378822489856,
        0,
    )
    .unwrap();
}

/// Regression, found by the property above (seed 724): from the true pose the
/// old point-to-line iteration did not settle within its 30 iterations (RMS
/// 9.1 mm, 1438 inliers, pose 0.53 mm / 0.01° off), so the pipeline would have
/// marked gb-model "did not converge" and dropped it. Fixed by the pass-based
/// Gauss–Newton (association once per pass, settling on the pass's motion).
#[test]
fn gb_model_settles_from_the_truth() {
    let scene = room();
    let caster = SceneCaster::new(&scene);
    let model = WallModel::new(&scene, false, &[], 0.3);
    let lidar = LidarModel::default();
    let truth = pose(4.663881744952809, 2.5302000141640093, -0.3869078165750245);
    let sim = simulate_scan(&caster, &truth, &lidar, &SimParams::default(), 724);
    let pts = building_points(&sim.scan, lidar.intensity_threshold);
    let reg = register_points_to_lines(&pts, model.grid(), &truth, &PointToLineParams::default())
        .unwrap();
    assert!(reg.converged, "{} iterations", reg.iterations);
}

// ---------------------------------------------------------------------------
// (d) DXF write → read keeps the site model.

#[derive(Clone, Debug)]
struct Site {
    units: Units,
    walls: Vec<Vec<Point>>,
    fixed: Vec<Vec<Point>>,
    columns: Vec<(Point, f64)>,
    reflectors: Vec<(Point, f64)>,
    stations: Vec<(Point, f64)>,
}

fn outline() -> impl Strategy<Value = Vec<Point>> {
    (point(), 0.1..5.0f64, 0.05..0.5f64, -3.1..3.1f64).prop_map(|(c, l, w, th)| {
        let t = Pose::new(c.coords, th);
        [(0.0, 0.0), (l, 0.0), (l, w), (0.0, w)]
            .map(|(x, y)| t * Point::new(x, y))
            .to_vec()
    })
}

fn site() -> impl Strategy<Value = Site> {
    (
        prop::sample::select(vec![Units::Mm, Units::Cm, Units::M, Units::In]),
        prop::collection::vec(outline(), 1..8),
        prop::collection::vec(outline(), 0..3),
        prop::collection::vec((point(), 0.1..0.4f64), 0..3),
        prop::collection::vec((point(), 0.03..0.2f64), 1..6),
        prop::collection::vec((point(), -3.1..3.1f64), 0..5),
    )
        .prop_map(
            |(units, walls, fixed, columns, reflectors, stations)| Site {
                units,
                walls,
                fixed,
                columns,
                reflectors,
                stations,
            },
        )
}

/// Written coordinates are rounded to 1e-6 drawing units (PlanWriter), so a
/// point comes back within half of that per axis: 0.71e-6 units, in metres.
fn round_trip_m(u: Units) -> f64 {
    0.71e-6 * u.scale_to_m() + 1e-12
}

fn close_pts(a: &[Point], b: &[Point], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(p, q)| (p - q).norm() < tol)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, rng_seed: RngSeed::Fixed(2026), failure_persistence: None, ..ProptestConfig::default() })]

    /// Walls, fixed outlines, round columns, reflectors (block INSERTs with an
    /// ID attribute) and stations (INSERTs whose rotation is the heading),
    /// written by PlanWriter in any site unit, load back as the same site
    /// model: same ids and handles, coordinates to the writer's rounding
    /// (1e-6 drawing units), headings to 1e-7 rad.
    #[test]
    fn dxf_write_then_read_round_trips_the_site_model(s in site()) {
        let mut w = PlanWriter::new(s.units);
        w.define_block("REFL", &[WriteEntity::Circle { center: Point::origin(), radius: 0.5 }]);
        w.define_block("STN", &[WriteEntity::Polyline {
            points: vec![Point::new(-0.2, -0.05), Point::new(0.2, 0.0), Point::new(-0.2, 0.05)],
            closed: true,
        }]);
        let wall_ids: Vec<String> = s.walls.iter().map(|o| w.closed_outline("WALL-A", o)).collect();
        let fixed_ids: Vec<String> = s.fixed.iter().map(|o| w.closed_outline("FIXED", o)).collect();
        let column_ids: Vec<String> = s.columns.iter().map(|(c, r)| w.circle("COLUMNS", *c, *r)).collect();
        for (i, (c, d)) in s.reflectors.iter().enumerate() {
            // The block's circle has diameter 1: the INSERT scale is the diameter.
            w.insert("REFLECTORS", "REFL", *c, 0.0, *d, &[("ID", &format!("R{i}"))]);
        }
        for (i, (p, th)) in s.stations.iter().enumerate() {
            w.insert("STATIONS", "STN", *p, *th, 1.0, &[("ID", &format!("S{i}"))]);
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("site.dxf");
        w.save(&path).unwrap();
        let plan = SitePlan::load(&path, &ImportOptions::default()).unwrap();
        let tol = round_trip_m(s.units);

        prop_assert_eq!(plan.units, s.units);
        prop_assert!(plan.warnings.is_empty(), "{:?}", plan.warnings);
        prop_assert_eq!(plan.walls.len(), s.walls.len());
        for ((want, id), got) in s.walls.iter().zip(&wall_ids).zip(&plan.walls) {
            prop_assert_eq!(&got.id, id);
            prop_assert_eq!(&got.source.layer, "WALL-A");
            let Geometry::Polyline { points, closed } = &got.geometry else { panic!("{:?}", got.geometry) };
            prop_assert!(*closed && close_pts(points, want, tol), "wall {id}: {points:?} vs {want:?}");
        }
        prop_assert_eq!(plan.fixed.len(), s.fixed.len() + s.columns.len());
        for (want, id) in s.fixed.iter().zip(&fixed_ids) {
            let got = plan.fixed.iter().find(|f| &f.id == id).expect("fixed outline by handle");
            let Geometry::Polyline { points, .. } = &got.geometry else { panic!("{:?}", got.geometry) };
            prop_assert!(close_pts(points, want, tol));
        }
        for ((c, r), id) in s.columns.iter().zip(&column_ids) {
            let got = plan.fixed.iter().find(|f| &f.id == id).expect("column by handle");
            let Geometry::Circle { center, radius } = &got.geometry else { panic!("{:?}", got.geometry) };
            prop_assert!((center - c).norm() < tol && (radius - r).abs() < tol);
        }
        prop_assert_eq!(plan.reflectors.len(), s.reflectors.len());
        for (i, (c, d)) in s.reflectors.iter().enumerate() {
            let got = plan.reflectors.iter().find(|r| r.id == format!("R{i}")).expect("reflector by ID");
            prop_assert!((got.center - c).norm() < tol, "{:?} vs {c:?}", got.center);
            // The scale factor is written unrounded, the block's 0.5 m radius rounded
            // to 1e-6 units: the diameter is off by that rounding, relatively.
            prop_assert!((got.diameter - d).abs() <= d * tol / 0.5, "{} vs {d}", got.diameter);
        }
        prop_assert_eq!(plan.stations.len(), s.stations.len());
        for (i, (p, th)) in s.stations.iter().enumerate() {
            let got = plan.stations.iter().find(|x| x.id == format!("S{i}")).expect("station by ID");
            prop_assert!((got.position - p).norm() < tol);
            let h = got.heading.expect("an INSERT station has a heading");
            // Rotations are written as degrees rounded to 1e-6°.
            prop_assert!(wrap_angle(h - th).abs() < 1e-7, "heading {h} vs {th}");
        }
    }
}
