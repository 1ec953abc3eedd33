//! `track`: a driving robot localized scan by scan with wheel odometry.
//! Drives simulated here, with known truth and known odometry errors.

use plansight::geom::{Point, Pose, pose, wrap_angle};
use plansight::lidar::{SimParams, simulate_scan};
use plansight::pipeline::ScanStatus;
use plansight::plan::{PlanWriter, Units};
use plansight::sequence::Project;
use plansight::track::{SceneSchedule, TrackError, TrackParams, TrackPoint, Tracker};
use plansight::visibility::SceneCaster;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::path::Path;

/// Wheel odometry with a distance scale error, a heading drift per metre and
/// white noise, integrated from the true increments.
struct Wheels {
    scale: f64,
    drift_rad_per_m: f64,
    pose: Pose,
    rng: ChaCha8Rng,
}

impl Wheels {
    fn new(scale: f64, drift_deg_per_m: f64, seed: u64) -> Wheels {
        Wheels {
            scale,
            drift_rad_per_m: drift_deg_per_m.to_radians(),
            pose: Pose::identity(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The odometry pose after the robot moved from `a` to `b` (truth).
    fn advance(&mut self, a: &Pose, b: &Pose) -> Pose {
        let d = a.inverse() * b;
        let dist = d.translation.vector.norm();
        let white = Normal::new(0.0, 1.0).unwrap();
        let k = 1.0 + self.scale + 0.002 * white.sample(&mut self.rng);
        let dth = d.rotation.angle() + self.drift_rad_per_m * dist;
        self.pose *= pose(k * d.translation.x, k * d.translation.y, dth);
        self.pose
    }
}

/// A straight-line drive from `from` to `to` at `speed` m/s, scans at 10 Hz.
fn leg(from: &Pose, to: &Pose, speed: f64) -> Vec<Pose> {
    let delta = to.translation.vector - from.translation.vector;
    let n = ((delta.norm() / speed) * 10.0).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| {
            let f = i as f64 / n as f64;
            let p = from.translation.vector + delta * f;
            let th =
                from.rotation.angle() + wrap_angle(to.rotation.angle() - from.rotation.angle()) * f;
            pose(p.x, p.y, th)
        })
        .collect()
}

struct Run {
    points: Vec<TrackPoint>,
    truth: Vec<Pose>,
}

/// Tracks `truth` (one pose per scan at 10 Hz) through the scene of `steps[i]`.
fn track(
    project: &Project,
    truth: &[Pose],
    steps: &[usize],
    wheels: &mut Wheels,
    seed: u64,
) -> Run {
    let params = TrackParams::new(project);
    let mut tracker = Tracker::new(project, params, &truth[0], (0.3, 5f64.to_radians()));
    let mut casters: Vec<Option<SceneCaster>> = vec![None; project.tasks.len() + 1];
    let mut points = Vec::new();
    let mut prev = truth[0];
    for (i, (t, &step)) in truth.iter().zip(steps).enumerate() {
        let caster = casters[step].get_or_insert_with(|| SceneCaster::new(&project.scene_at(step)));
        let scan = simulate_scan(
            caster,
            t,
            &project.lidar,
            &SimParams::default(),
            seed * 100_000 + i as u64,
        )
        .scan;
        let odom = wheels.advance(&prev, t);
        prev = *t;
        points.push(
            tracker
                .step(i as f64 * 0.1, &scan, Some(&odom), step)
                .unwrap(),
        );
    }
    Run {
        points,
        truth: truth.to_vec(),
    }
}

fn error_mm(p: &TrackPoint, t: &Pose) -> Option<(f64, f64, f64)> {
    let q = p.pose.as_ref()?;
    Some((
        (q.x - t.translation.x) * 1000.0,
        (q.y - t.translation.y) * 1000.0,
        wrap_angle(q.theta - t.rotation.angle()).to_degrees(),
    ))
}

/// A 2 m wide corridor, its two walls 60 m long, no reflectors; two tasks,
/// the first building both walls. A 180° lidar at 1°, 10 m range, σ = 10 mm.
fn corridor(dir: &Path) -> Project {
    let mut w = PlanWriter::new(Units::Mm);
    let rect = |x0: f64, x1: f64, y0: f64, y1: f64| {
        vec![
            Point::new(x0, y0),
            Point::new(x1, y0),
            Point::new(x1, y1),
            Point::new(x0, y1),
        ]
    };
    w.closed_outline("WALL-S", &rect(-15.0, 45.0, -1.2, -1.0));
    w.closed_outline("WALL-N", &rect(-15.0, 45.0, 1.0, 1.2));
    w.save(dir.join("corridor.dxf")).unwrap();
    let toml = "[plan]\nfile = \"corridor.dxf\"\n\n[layers]\nreflectors = []\n\n\
        [lidar]\nangular_resolution_deg = 1.0\nfirst_beam_deg = -90.0\nfov_deg = 180.0\nmax_range_m = 10.0\nrange_sigma_m = 0.01\n\n\
        [[task]]\nid = \"A\"\npose = { x = 0.0, y = 0.0, heading_deg = 0.0 }\nbuild = [\"WALL-S\", \"WALL-N\"]\n\n\
        [[task]]\nid = \"B\"\npose = { x = 30000.0, y = 0.0, heading_deg = 0.0 }\n";
    let path = dir.join("corridor.toml");
    std::fs::write(&path, toml).unwrap();
    Project::load(&path).unwrap()
}

#[test]
fn in_a_corridor_odometry_carries_the_length_and_the_walls_fix_the_width() {
    let dir = tempfile::tempdir().unwrap();
    let project = corridor(dir.path());
    let truth = leg(&pose(0.0, 0.0, 0.0), &pose(30.0, 0.0, 0.0), 0.5);
    // The walls stand from the start: the scene after task A.
    let steps = vec![1; truth.len()];
    let mut wheels = Wheels::new(0.015, 0.4, 3);
    let run = track(&project, &truth, &steps, &mut wheels, 3);

    let mut worst_across: f64 = 0.0;
    for (p, t) in run.points.iter().zip(&run.truth).skip(1) {
        assert_ne!(
            p.status,
            ScanStatus::Lost,
            "at {} s: {:?}",
            p.time,
            p.reasons
        );
        let (ex, ey, _) = error_mm(p, t).expect("a pose at every scan");
        let c = p.covariance.unwrap();
        let (sx, sy) = (c[0][0].sqrt() * 1000.0, c[1][1].sqrt() * 1000.0);
        assert!(
            ex.abs() <= 3.0 * sx,
            "at {} s: along error {ex:.1} mm beyond 3σ = {:.1} mm",
            p.time,
            3.0 * sx
        );
        worst_across = worst_across.max(ey.abs());
        if t.translation.x > 5.0 {
            // The reported covariance names the length as the weak direction.
            assert!(
                sx > 10.0 * sy,
                "at {} s: σ along {sx:.1} mm, across {sy:.1} mm",
                p.time
            );
            assert_eq!(p.status, ScanStatus::Weak, "{:?}", p.reasons);
        }
    }
    let last = run.points.last().unwrap();
    eprintln!(
        "corridor: across ≤ {worst_across:.2} mm; end {:?} σ {:?}; status {:?}",
        error_mm(last, run.truth.last().unwrap()),
        last.covariance.map(|c| (c[0][0].sqrt(), c[1][1].sqrt())),
        last.status
    );
    assert!(
        worst_across <= 3.0,
        "across error up to {worst_across:.2} mm"
    );
    // The scale error did show along the corridor: 1.5 % of 30 m.
    let (ex, _, _) = error_mm(run.points.last().unwrap(), run.truth.last().unwrap()).unwrap();
    assert!(
        ex.abs() > 100.0,
        "along error {ex:.0} mm: the odometry error did not show"
    );
}

fn demo() -> Project {
    Project::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tasks/demo-floor.toml"
    ))
    .unwrap()
}

#[test]
fn a_kidnapped_robot_is_lost_then_back_on_the_reflectors() {
    let project = demo();
    // The open site (before S1's wall), every reflector in view: from S1 east
    // 3 m; after 1.5 m the robot is carried 2 m north between two scans.
    let s1 = project.tasks[0].planned;
    let a = leg(&s1, &(s1 * pose(0.0, -1.5, 0.0)), 0.5);
    let jump = *a.last().unwrap() * pose(-2.0, 0.0, 0.0);
    let b = leg(&jump, &(jump * pose(0.0, -1.5, 0.0)), 0.5);
    let kidnap = a.len();
    let truth: Vec<Pose> = a.into_iter().chain(b).collect();
    let mut wheels = Wheels::new(0.015, 0.4, 5);
    let params = TrackParams::new(&project);
    let mut tracker = Tracker::new(&project, params, &truth[0], (0.3, 0.1));
    let caster = SceneCaster::new(&project.scene_at(0));
    let mut points = Vec::new();
    for (i, t) in truth.iter().enumerate() {
        let scan = simulate_scan(
            &caster,
            t,
            &project.lidar,
            &SimParams::default(),
            900 + i as u64,
        )
        .scan;
        // The wheels do not see the robot carried off.
        let odom = match i {
            0 => wheels.pose,
            i if i == kidnap => wheels.pose,
            i => wheels.advance(&truth[i - 1], t),
        };
        points.push(tracker.step(i as f64 * 0.1, &scan, Some(&odom), 0).unwrap());
    }
    for (p, t) in points.iter().zip(&truth).take(kidnap) {
        assert_eq!(
            p.status,
            ScanStatus::Ok,
            "before the jump at {} s: {:?}",
            p.time,
            p.reasons
        );
        let (ex, ey, _) = error_mm(p, t).unwrap();
        assert!(ex.hypot(ey) < 5.0, "before the jump: {ex:.1}, {ey:.1} mm");
    }
    // Within 2 s: LOST said, then a pose within 5 mm again.
    let window = &points[kidnap..kidnap + 20];
    let lost = window.iter().position(|p| p.status == ScanStatus::Lost);
    assert!(lost.is_some(), "the jump was never reported LOST");
    let back_at = (window.iter().zip(&truth[kidnap..])).position(|(p, t)| {
        p.status == ScanStatus::Ok && error_mm(p, t).is_some_and(|(x, y, _)| x.hypot(y) < 5.0)
    });
    let back_at = back_at.expect("not back within 2 s");
    eprintln!(
        "kidnap: lost at +{lost:?}, back at +{back_at}: {:?}",
        window.iter().map(|p| p.status).collect::<Vec<_>>()
    );
    assert!(back_at > lost.unwrap());
    for (p, t) in points.iter().zip(&truth).skip(kidnap + back_at) {
        let (ex, ey, _) = error_mm(p, t).expect("a pose after re-localizing");
        assert!(
            ex.hypot(ey) < 5.0,
            "after re-localizing at {} s: {ex:.1}, {ey:.1} mm",
            p.time
        );
    }
}

#[test]
fn bad_scans_and_times_are_errors_naming_what_is_wrong() {
    let project = demo();
    let params = TrackParams::new(&project);
    let s1 = project.tasks[0].planned;
    let mut tracker = Tracker::new(&project, params, &s1, (0.3, 0.1));
    let caster = SceneCaster::new(&project.scene_at(0));
    let scan = simulate_scan(&caster, &s1, &project.lidar, &SimParams::default(), 1).scan;
    tracker.step(10.0, &scan, None, 0).unwrap();
    let e = tracker.step(9.5, &scan, None, 0).unwrap_err();
    assert_eq!(
        e,
        TrackError::TimeBackwards {
            previous: 10.0,
            now: 9.5
        }
    );
    let mut coarse = project.lidar.clone();
    coarse.angular_resolution_deg = 1.0;
    let short = simulate_scan(&caster, &s1, &coarse, &SimParams::default(), 1).scan;
    let e = tracker.step(11.0, &short, None, 0).unwrap_err();
    assert!(
        e.to_string().contains("360 beams") && e.to_string().contains("3600"),
        "{e}"
    );
}

#[test]
fn the_schedule_puts_each_tasks_walls_after_its_station_time() {
    let s = SceneSchedule::from_times(vec![10.0, 20.0, 30.0]);
    assert_eq!(s.step_at(5.0), 0);
    assert_eq!(s.step_at(10.0), 0);
    assert_eq!(s.step_at(10.1), 1);
    assert_eq!(s.step_at(31.0), 3);
}

/// Per-scan errors of a tracked drive against its truth: position (mm),
/// heading (degrees), and the status counts.
struct DriveErrors {
    position_mm: Vec<f64>,
    heading_deg: Vec<f64>,
    ok: usize,
    weak: usize,
    degraded: usize,
    lost: usize,
}

fn drive_errors(points: &[TrackPoint], truth: &[(f64, Pose)]) -> DriveErrors {
    let mut e = DriveErrors {
        position_mm: Vec::new(),
        heading_deg: Vec::new(),
        ok: 0,
        weak: 0,
        degraded: 0,
        lost: 0,
    };
    for (p, (_, t)) in points.iter().zip(truth) {
        match p.status {
            ScanStatus::Ok => e.ok += 1,
            ScanStatus::Weak => e.weak += 1,
            ScanStatus::Degraded => e.degraded += 1,
            ScanStatus::Lost => e.lost += 1,
        }
        if let Some((x, y, th)) = error_mm(p, t) {
            e.position_mm.push(x.hypot(y));
            e.heading_deg.push(th.abs());
        }
    }
    e.position_mm.sort_by(f64::total_cmp);
    e.heading_deg.sort_by(f64::total_cmp);
    e
}

fn quantile(v: &[f64], q: f64) -> f64 {
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn the_demo_floor_driven_is_tracked_at_every_scan() {
    use plansight::lidar::drive::{DriveParams, simulate_drive};
    use plansight::track::track_scans;
    let project = demo();
    let drive = simulate_drive(&project, &DriveParams::default(), 1).unwrap();
    let schedule = SceneSchedule::from_stations(&project, &drive.stations).unwrap();
    let params = TrackParams::new(&project);
    let mut tracker = Tracker::new(&project, params, &project.tasks[0].planned, (0.3, 0.1));
    let points = track_scans(
        &mut tracker,
        drive.scans(),
        Some(&drive.odometry),
        &schedule,
        |_| {},
    )
    .unwrap();
    // The schedule builds task k's walls from its station time, mid-stop; the
    // crew puts them up a little later: then the tracker expects walls not yet there.
    let early = (drive.truth.iter().zip(&drive.scene_step))
        .filter(|((t, _), s)| schedule.step_at(*t) != **s)
        .count();
    assert!(early > 0);
    let e = drive_errors(&points, &drive.truth);
    let n = points.len();
    eprintln!(
        "demo drive: {n} scans, OK {} WEAK {} DEGRADED {} LOST {}; position median {:.2} p95 {:.2} max {:.2} mm; heading median {:.4}°",
        e.ok,
        e.weak,
        e.degraded,
        e.lost,
        quantile(&e.position_mm, 0.5),
        quantile(&e.position_mm, 0.95),
        e.position_mm.last().unwrap(),
        quantile(&e.heading_deg, 0.5)
    );
    let mut nees = Vec::new();
    for (p, (_, t)) in points.iter().zip(&drive.truth) {
        if let (Some(q), Some(c)) = (&p.pose, &p.covariance) {
            let e = nalgebra::Vector3::new(
                q.x - t.translation.x,
                q.y - t.translation.y,
                wrap_angle(q.theta - t.rotation.angle()),
            );
            let m = nalgebra::Matrix3::from_fn(|i, j| c[i][j]);
            if let Some(mi) = m.try_inverse() {
                nees.push((e.transpose() * mi * e)[0]);
            }
        }
    }
    nees.sort_by(f64::total_cmp);
    let nees_mean = nees.iter().sum::<f64>() / nees.len() as f64;
    eprintln!(
        "NEES mean {nees_mean:.2} median {:.2} p95 {:.2}",
        quantile(&nees, 0.5),
        quantile(&nees, 0.95)
    );
    // The reported covariance covers the error: NEES near its 3 degrees of freedom.
    assert!((2.0..=4.5).contains(&nees_mean), "NEES {nees_mean:.2}");
    for p in points
        .iter()
        .filter(|p| p.status != ScanStatus::Ok)
        .take(10)
    {
        eprintln!(
            "  {:.1} s {:?} step {}: {:?}",
            p.time, p.status, p.step, p.reasons
        );
    }
    assert_eq!(e.lost, 0);
    assert!(e.ok * 100 >= 99 * n, "{} of {n} scans OK", e.ok);
    assert!(quantile(&e.position_mm, 0.5) <= 2.0);
    assert!(quantile(&e.position_mm, 0.95) <= 6.0);
    assert!(*e.position_mm.last().unwrap() <= 20.0);
    assert!(quantile(&e.heading_deg, 0.5) <= 0.05);
}
