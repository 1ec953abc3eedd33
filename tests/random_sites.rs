//! Random sites (issue 19, part 2): does the fused pose's covariance cover
//! its error, and does a stop within the tolerance pass?
//!
//! A seeded generator builds sites the shipped examples do not cover: closed
//! outlines (solids: plates, columns, L-shaped blocks; one site in four rich
//! in columns, i.e. in short faces and corners), open thin walls (one to three
//! segments), sometimes one closed outline enclosing the robot (a room or a
//! hoarding), and 4–8 reflectors (0.1 m columns, 2–8 m from the station). The robot stops in free
//! space up to 60 mm and 2° off its planned pose (a third of the stops within
//! the placement tolerance), a 0.25° lidar with σ = 10 mm scans, and the
//! per-scan estimator localizes from the planned pose.
//!
//! Required (issue 19): fused median ≤ 1 mm and p95 ≤ 3 mm; the normalized
//! estimation error squared (NEES, 3 dof) averages 2.4–3.6 with ≤ 0.5 % of
//! the stations outside the 99.7 % ellipse; no station whose status is OK or
//! whose verdict is PASS has a pose more than 3σ (outside the 99.7 % ellipse)
//! and 5 mm from the truth; no false alarm on a stop within the tolerance
//! (a reflector excluded as inconsistent, or a verdict other than PASS).
//!
//! Measured (1200 stations, 3–5 s on two cores): before the fixes NEES 3.18
//! with 0.58 % outside the ellipse, 7 false alarms of 400; now NEES 2.56,
//! 0.17 % outside, none; median 0.46 mm, p95 1.17 mm. (Two other seeds:
//! NEES 2.57 and 2.58, 0.50 % and 0.42 % outside. A consistent estimator has
//! 0.3 % outside; on 1200 stations it exceeds 0.5 % about one seed in twelve.)

use nalgebra::Vector3;
use plansight::geom::{Point, Pose, Vec2, pose, wrap_angle};
use plansight::lidar::{LidarModel, SimParams, simulate_scan};
use plansight::pipeline::{ScanStatus, StationParams, estimate_scan};
use plansight::plan::{Geometry, Reflector, Source, Wall};
use plansight::sequence::Scene;
use plansight::verify::{Tolerance, Verdict, verify_placement};
use plansight::visibility::SceneCaster;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Chi-square, 3 dof, 99.7 %.
const CHI2_3DOF_997: f64 = 14.16;

fn source(id: &str, layer: &str) -> Source {
    Source {
        layer: layer.into(),
        handle: id.into(),
    }
}

fn polyline(id: &str, pts: Vec<Point>, closed: bool) -> Wall {
    Wall {
        id: id.into(),
        source: source(id, "A-WALL"),
        geometry: Geometry::Polyline {
            points: pts,
            closed,
        },
    }
}

/// Distance from `p` to the segment a–b.
fn seg_dist(p: &Point, a: &Point, b: &Point) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

fn inside(p: &Point, poly: &[Point]) -> bool {
    let mut c = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y) {
            c = !c;
        }
    }
    c
}

/// The segments of a wall's outline.
fn segments(w: &Wall) -> Vec<(Point, Point)> {
    match &w.geometry {
        Geometry::Polyline { points, closed } => {
            let mut s: Vec<_> = points.windows(2).map(|p| (p[0], p[1])).collect();
            if *closed {
                s.push((points[points.len() - 1], points[0]));
            }
            s
        }
        Geometry::Circle { .. } => Vec::new(),
    }
}

fn clearance(p: &Point, walls: &[Wall]) -> f64 {
    walls
        .iter()
        .flat_map(segments)
        .map(|(a, b)| seg_dist(p, &a, &b))
        .fold(f64::INFINITY, f64::min)
}

/// Inside a solid (a closed outline that does not enclose the station).
fn in_solid(p: &Point, walls: &[Wall], station: &Point) -> bool {
    walls.iter().any(|w| match &w.geometry {
        Geometry::Polyline {
            points,
            closed: true,
        } => !inside(station, points) && inside(p, points),
        _ => false,
    })
}

/// A rectangle w × h centred at c, turned by a (counter-clockwise).
fn rect(c: Point, w: f64, h: f64, a: f64) -> Vec<Point> {
    let (s, co) = a.sin_cos();
    [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)]
        .iter()
        .map(|&(u, v)| {
            let d = Vec2::new(u * w, v * h);
            c + Vec2::new(co * d.x - s * d.y, s * d.x + co * d.y)
        })
        .collect()
}

/// A random site around a station at the origin: the scene and the planned pose.
fn site(rng: &mut ChaCha8Rng, k: usize) -> (Scene, Pose) {
    let station = Point::origin();
    let mut walls: Vec<Wall> = Vec::new();
    let enclosed = rng.random_bool(0.35);
    let half = rng.random_range(6.0..12.0);
    if enclosed {
        // A room or hoarding around the robot, sometimes clockwise.
        let (w, h) = (
            rng.random_range(2.0 * half * 0.7..2.0 * half),
            rng.random_range(2.0 * half * 0.7..2.0 * half),
        );
        let c = Point::new(
            rng.random_range(-0.3..0.3) * w,
            rng.random_range(-0.3..0.3) * h,
        );
        let mut r = rect(c, w, h, rng.random_range(-0.5..0.5));
        if rng.random_bool(0.5) {
            r.reverse();
        }
        if clearance(&station, &[polyline("e", r.clone(), true)]) > 1.5 && inside(&station, &r) {
            walls.push(polyline(&format!("enc{k}"), r, true));
        }
    }
    let around = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| {
        let (r, a) = (rng.random_range(lo..hi), rng.random_range(-3.2..3.2f64));
        Point::new(r * a.cos(), r * a.sin())
    };
    let fits = |w: &Wall, walls: &[Wall]| {
        let segs = segments(w);
        let near_station = segs.iter().any(|(a, b)| seg_dist(&station, a, b) < 1.2);
        let enclosing = walls.iter().find(|e| e.id.starts_with("enc"));
        let outside_enc = enclosing.is_some_and(|e| {
            let Geometry::Polyline { points, .. } = &e.geometry else {
                return false;
            };
            segs.iter()
                .any(|(a, b)| !inside(a, points) || !inside(b, points))
        });
        let touches = walls.iter().flat_map(segments).any(|(c, d)| {
            segs.iter()
                .any(|(a, b)| seg_dist(a, &c, &d) < 0.3 || seg_dist(&c, a, b) < 0.3)
        });
        !near_station && !outside_enc && !touches
    };
    // One site in four is rich in columns: short faces and corners.
    let columns = k % 4 == 1;
    let solids = if columns {
        rng.random_range(6..=14)
    } else {
        rng.random_range(1..=5)
    };
    let thin = rng.random_range(1..=5);
    for i in 0..solids + thin {
        for _ in 0..20 {
            let c = around(rng, 2.0, 11.0);
            let w = if i < solids {
                let pts = match if columns { 0 } else { rng.random_range(0..3) } {
                    // A column.
                    0 => {
                        let s = rng.random_range(0.2..0.6);
                        rect(c, s, s, rng.random_range(0.0..1.6))
                    }
                    // A plate or wall with thickness.
                    1 => rect(
                        c,
                        rng.random_range(0.1..0.3),
                        rng.random_range(1.0..5.0),
                        rng.random_range(0.0..3.2),
                    ),
                    // An L-shaped block.
                    _ => {
                        let (a, b, t) = (
                            rng.random_range(1.0..3.0),
                            rng.random_range(1.0..3.0),
                            rng.random_range(0.2..0.5),
                        );
                        let l = [(0.0, 0.0), (a, 0.0), (a, t), (t, t), (t, b), (0.0, b)];
                        let r = rng.random_range(0.0..6.3f64);
                        let (s, co) = r.sin_cos();
                        l.iter()
                            .map(|&(u, v)| c + Vec2::new(co * u - s * v, s * u + co * v))
                            .collect()
                    }
                };
                let mut pts = pts;
                if rng.random_bool(0.5) {
                    pts.reverse();
                }
                polyline(&format!("s{k}-{i}"), pts, true)
            } else {
                // A thin face: one to three segments.
                let mut pts = vec![c];
                let mut dir = rng.random_range(0.0..6.3f64);
                for _ in 0..rng.random_range(1..=3) {
                    let len = rng.random_range(1.0..6.0);
                    let last = pts[pts.len() - 1];
                    pts.push(last + Vec2::new(dir.cos(), dir.sin()) * len);
                    dir +=
                        if rng.random_bool(0.5) { 1.0 } else { -1.0 } * rng.random_range(0.6..2.0);
                }
                polyline(&format!("t{k}-{i}"), pts, false)
            };
            if fits(&w, &walls) {
                walls.push(w);
                break;
            }
        }
    }
    let mut reflectors: Vec<Reflector> = Vec::new();
    let n = rng.random_range(4..=8);
    let enc_poly = walls.iter().find_map(|e| match &e.geometry {
        Geometry::Polyline { points, .. } if e.id.starts_with("enc") => Some(points.clone()),
        _ => None,
    });
    for j in 0..n {
        for _ in 0..50 {
            // 0.25° beams: at 8 m a 0.1 m column still takes three or more.
            let p = around(rng, 2.0, 8.0);
            let ok = clearance(&p, &walls) > 0.3
                && !in_solid(&p, &walls, &station)
                && enc_poly.as_ref().is_none_or(|e| inside(&p, e))
                && reflectors.iter().all(|r| (r.center - p).norm() > 1.0);
            if ok {
                reflectors.push(Reflector {
                    id: format!("R{k}-{j}"),
                    source: source(&format!("R{k}-{j}"), "REFLECTORS"),
                    center: p,
                    diameter: 0.1,
                    sigma_m: None,
                });
                break;
            }
        }
    }
    let plan = pose(
        0.0,
        0.0,
        rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
    );
    (
        Scene {
            task_index: 1,
            fixed: Vec::new(),
            reflectors,
            walls,
        },
        plan,
    )
}

/// What one station gave.
#[derive(Debug)]
struct Station {
    k: usize,
    within: bool,
    status: ScanStatus,
    verdict: Verdict,
    /// Position error (m), NEES (3 dof); `None` when there is no pose.
    err: Option<(f64, f64)>,
    inconsistent: Vec<String>,
    concerns: Vec<String>,
    sigma: [f64; 3],
    heading_err: f64,
    /// NEES of the wall estimate and of the reflector fix alone, and the
    /// integrity check's d² between them.
    sources: [Option<f64>; 3],
    /// Per detection of a drawn reflector: beams, range, NEES (2 dof) of its centre.
    detections: Vec<(usize, f64, f64, f64)>,
}

fn nees_of(e: &plansight::localize::fusion::PoseEstimate, truth: &Pose) -> f64 {
    let d = Vector3::new(
        e.pose.translation.x - truth.translation.x,
        e.pose.translation.y - truth.translation.y,
        wrap_angle(e.pose.rotation.angle() - truth.rotation.angle()),
    );
    e.covariance
        .try_inverse()
        .map_or(f64::INFINITY, |i| (d.transpose() * i * d)[(0, 0)])
}

fn station(k: usize, lidar: &LidarModel) -> Station {
    let mut rng = ChaCha8Rng::seed_from_u64(1900 + k as u64);
    let (scene, plan) = site(&mut rng, k);
    // A third of the stops within the tolerance (10 mm, 0.5°), with a margin
    // for the estimate's own error; the rest up to 60 mm and 2° off.
    let within = k.is_multiple_of(3);
    let (r, th) = if within {
        (rng.random_range(0.0..0.006), rng.random_range(-0.3..0.3f64))
    } else {
        (rng.random_range(0.0..0.060), rng.random_range(-2.0..2.0f64))
    };
    let a = rng.random_range(0.0..6.3f64);
    let truth = plan * pose(r * a.cos(), r * a.sin(), th.to_radians());
    let scan = simulate_scan(
        &SceneCaster::new(&scene),
        &truth,
        lidar,
        &SimParams::default(),
        k as u64,
    )
    .scan;
    // The generator builds every wall exactly where it is drawn: say so.
    let tol = Tolerance {
        wall_mm: 0.0,
        ..Tolerance::default()
    };
    let fix = estimate_scan(
        &scene,
        &[],
        &scan,
        &plan,
        lidar,
        &StationParams::new(lidar, &tol),
    );
    let placement = verify_placement(&plan, fix.estimate.as_ref(), &fix.concerns, &tol);
    let (err, sigma, heading_err) = match &fix.estimate {
        Some(e) => {
            let d = Vector3::new(
                e.pose.translation.x - truth.translation.x,
                e.pose.translation.y - truth.translation.y,
                wrap_angle(e.pose.rotation.angle() - truth.rotation.angle()),
            );
            let nees = e
                .covariance
                .try_inverse()
                .map_or(f64::INFINITY, |i| (d.transpose() * i * d)[(0, 0)]);
            let c = e.covariance;
            (
                Some((d.xy().norm(), nees)),
                [c[(0, 0)].sqrt(), c[(1, 1)].sqrt(), c[(2, 2)].sqrt()],
                d.z,
            )
        }
        None => (None, [0.0; 3], 0.0),
    };
    let we = fix.wall_estimate.estimate.as_ref();
    let re = fix.reflector_estimate.as_ref();
    let d2 = match (we, re) {
        (Some(w), Some(r)) => {
            let d = Vector3::new(
                w.pose.translation.x - r.pose.translation.x,
                w.pose.translation.y - r.pose.translation.y,
                wrap_angle(w.pose.rotation.angle() - r.pose.rotation.angle()),
            );
            (w.covariance + r.covariance)
                .try_inverse()
                .map(|i| (d.transpose() * i * d)[(0, 0)])
        }
        _ => None,
    };
    let sources = [
        we.filter(|_| fix.wall_estimate.unconstrained == 0)
            .map(|e| nees_of(e, &truth)),
        re.map(|e| nees_of(e, &truth)),
        d2,
    ];
    let inv = truth.inverse();
    let detections = (fix.reflectors.detections.iter())
        .zip(&fix.reflectors.centre_extra)
        .filter_map(|(d, extra)| {
            let r = scene.reflectors.iter().min_by(|a, b| {
                ((inv * a.center) - d.center)
                    .norm()
                    .total_cmp(&((inv * b.center) - d.center).norm())
            })?;
            let e = d.center - inv * r.center;
            // As the fit sees it: the centre fit's covariance, what it leaves
            // out, and the drawing's 1 mm.
            let c = d.covariance + extra + nalgebra::Matrix2::identity() * 1e-6;
            let n2 = (e.transpose() * c.try_inverse()? * e)[(0, 0)];
            // Across the beam, in units of its σ.
            let t = Vec2::new(-d.center.y, d.center.x) / d.range;
            let zt = e.dot(&t) / (t.transpose() * c * t)[(0, 0)].sqrt();
            ((e.norm()) < 0.2).then_some((d.points, d.range, n2, zt))
        })
        .collect();
    Station {
        detections,
        sources,
        k,
        within,
        status: fix.status,
        verdict: placement.verdict,
        err,
        inconsistent: (fix.reflectors_excluded.iter())
            .filter(|e| e.reason.contains("inconsistent"))
            .map(|e| format!("{}: {}", e.id, e.reason))
            .collect(),
        concerns: fix.concerns,
        sigma,
        heading_err,
    }
}

fn quantile(v: &[f64], q: f64) -> f64 {
    v[((v.len() as f64 - 1.0) * q).round() as usize]
}

#[test]
fn the_fused_covariance_covers_the_error_and_stops_within_tolerance_pass() {
    let lidar = LidarModel {
        angular_resolution_deg: 0.25,
        ..LidarModel::default()
    };
    let n = 1200;
    let t0 = std::time::Instant::now();
    let stations: Vec<Station> = (0..n).into_par_iter().map(|k| station(k, &lidar)).collect();
    let secs = t0.elapsed().as_secs_f64();

    let posed: Vec<&Station> = stations.iter().filter(|s| s.err.is_some()).collect();
    let mut errs: Vec<f64> = posed.iter().map(|s| s.err.unwrap().0).collect();
    errs.sort_by(f64::total_cmp);
    let nees: Vec<f64> = posed.iter().map(|s| s.err.unwrap().1).collect();
    let mean_nees = nees.iter().sum::<f64>() / nees.len() as f64;
    let outside = nees.iter().filter(|&&d| d > CHI2_3DOF_997).count();
    let outside_frac = outside as f64 / nees.len() as f64;
    let confident_wrong: Vec<&Station> = (posed.iter().copied())
        .filter(|s| s.status == ScanStatus::Ok || s.verdict == Verdict::Pass)
        .filter(|s| {
            let (e, d2) = s.err.unwrap();
            e > 0.005 && d2 > CHI2_3DOF_997
        })
        .collect();
    let within: Vec<&Station> = stations.iter().filter(|s| s.within).collect();
    let false_alarms: Vec<&Station> = (within.iter().copied())
        .filter(|s| !s.inconsistent.is_empty() || s.verdict != Verdict::Pass)
        .collect();
    let count = |st: ScanStatus| stations.iter().filter(|s| s.status == st).count();
    eprintln!(
        "MEASURE {n} stations in {secs:.1} s: {} posed (OK {}, WEAK {}, DEGRADED {}, LOST {}); \
         median {:.3} mm, p95 {:.3} mm, max {:.3} mm; NEES mean {mean_nees:.2}, \
         median {:.2}; outside 99.7 %: {outside} ({:.2} %); confident wrong: {}; \
         false alarms: {} of {} within tolerance",
        posed.len(),
        count(ScanStatus::Ok),
        count(ScanStatus::Weak),
        count(ScanStatus::Degraded),
        count(ScanStatus::Lost),
        quantile(&errs, 0.5) * 1e3,
        quantile(&errs, 0.95) * 1e3,
        errs[errs.len() - 1] * 1e3,
        {
            let mut v = nees.clone();
            v.sort_by(f64::total_cmp);
            quantile(&v, 0.5)
        },
        outside_frac * 100.0,
        confident_wrong.len(),
        false_alarms.len(),
        within.len(),
    );
    for (i, name) in ["gb-model", "reflector fix", "integrity d²"]
        .iter()
        .enumerate()
    {
        let mut v: Vec<f64> = stations.iter().filter_map(|s| s.sources[i]).collect();
        v.sort_by(f64::total_cmp);
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        let out = v.iter().filter(|&&d| d > CHI2_3DOF_997).count();
        eprintln!(
            "MEASURE {name}: {} stations, mean {mean:.2}, median {:.2}, p99 {:.1}, max {:.1}, > 14.16: {out} ({:.2} %), > 21.1: {}",
            v.len(),
            quantile(&v, 0.5),
            quantile(&v, 0.99),
            v[v.len() - 1],
            out as f64 * 100.0 / v.len().max(1) as f64,
            v.iter().filter(|&&d| d > 21.108).count()
        );
    }
    for lo in [3usize, 4, 5, 6, 8, 11, 16] {
        let hi = match lo {
            3 => 4,
            4 => 5,
            5 => 6,
            6 => 8,
            8 => 11,
            11 => 16,
            _ => 1000,
        };
        let v: Vec<f64> = (stations.iter())
            .flat_map(|s| s.detections.iter())
            .filter(|d| d.0 >= lo && d.0 < hi)
            .map(|d| d.2)
            .collect();
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        let sel: Vec<_> = (stations.iter())
            .flat_map(|s| s.detections.iter())
            .filter(|d| d.0 >= lo && d.0 < hi)
            .collect();
        let rt = (sel.iter().map(|d| d.3 * d.3).sum::<f64>() / sel.len().max(1) as f64).sqrt();
        eprintln!(
            "MEASURE detections {lo}..{hi} beams: {} centre NEES (2 dof) mean {mean:.2}, > 13.8: {}; across the beam: RMS z {rt:.2}, |z| > 3.7: {}",
            v.len(),
            v.iter().filter(|&&d| d > 13.8).count(),
            sel.iter().filter(|d| d.3.abs() > 3.7).count(),
        );
    }
    let mut worst: Vec<&&Station> = posed.iter().collect();
    worst.sort_by(|a, b| b.err.unwrap().1.total_cmp(&a.err.unwrap().1));
    for s in worst.iter().take(8) {
        let (e, d2) = s.err.unwrap();
        eprintln!(
            "  worst NEES: station {} {:?} {:?}: {:.2} mm, {:.4}°, NEES {d2:.1}, σ {:.2} {:.2} mm {:.4}°; {:?}",
            s.k,
            s.status,
            s.verdict,
            e * 1e3,
            s.heading_err.to_degrees(),
            s.sigma[0] * 1e3,
            s.sigma[1] * 1e3,
            s.sigma[2].to_degrees(),
            s.concerns
        );
    }
    for s in &false_alarms {
        eprintln!(
            "  false alarm: station {} {:?} {:?} {:?} excluded {:?}",
            s.k, s.status, s.verdict, s.concerns, s.inconsistent
        );
    }
    for s in &stations {
        if s.err.is_none() {
            eprintln!("  lost: station {} {:?}", s.k, s.concerns);
        }
    }
    assert!(posed.len() >= n * 95 / 100, "{} of {n} posed", posed.len());
    assert!(quantile(&errs, 0.5) <= 0.001, "median {errs:?}");
    assert!(quantile(&errs, 0.95) <= 0.003, "p95");
    assert!((2.4..=3.6).contains(&mean_nees), "NEES mean {mean_nees}");
    assert!(
        outside_frac <= 0.005,
        "{outside} outside the 99.7 % ellipse"
    );
    assert!(confident_wrong.is_empty(), "{confident_wrong:?}");
    assert!(
        false_alarms.is_empty(),
        "{} false alarms",
        false_alarms.len()
    );
}
