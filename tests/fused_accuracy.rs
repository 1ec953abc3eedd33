//! The accuracy claims of `fused` (issue 5, "Accuracy to reach"), end to end
//! through `pipeline::Runner` on the simulator: σ = 10 mm, true poses up to
//! 30 mm / 1° off the plan, seeded Monte Carlo, errors read from
//! `StationRecord.truth`.
//!
//! Each Monte Carlo run localizes one station with a fresh `Runner` (seed =
//! the run number), as if it were the first station of a run: `fused` does not
//! use the previous station (only the paper's scan-to-scan methods and MALOBAL
//! do, and those are then skipped, which keeps the file fast), and in a
//! fault-free run no wall is flagged off-plan that could carry over.
//! A station the fused estimate gives up on (LOST) counts as an infinite error.
//!
//! Runs per station: 100 (the minimum) at every station of both sites.

use plansight::pipeline::{Runner, ScanSource, SimFaults, StationRecord};
use plansight::sequence::Project;

fn project(name: &str) -> Project {
    Project::load(format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Monte Carlo runs at a fully sampled station. With 100 runs the sample
/// median sits within about ±13 % of the true median and the 95th percentile
/// within about ±25 % (order-statistic bounds, 95 % confidence).
const RUNS: u64 = 100;

/// Per-station errors over the runs.
struct StationErrors {
    task: String,
    condition: u8,
    position: Vec<f64>,
    heading: Vec<f64>,
    /// Signed errors (x, y metres, drawing frame) of the runs with an estimate.
    signed: Vec<[f64; 2]>,
}

/// Per axis: the mean signed error (the bias, metres) and its ratio to the
/// sample standard deviation.
fn bias(v: &[[f64; 2]]) -> [(f64, f64); 2] {
    let n = v.len().max(2) as f64;
    [0, 1].map(|i| {
        let m = v.iter().map(|e| e[i]).sum::<f64>() / n;
        let sd = (v.iter().map(|e| (e[i] - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        (m, m / sd)
    })
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

/// Station `k` of `p` over `runs` seeds, each a fresh runner on `source()`.
fn monte_carlo(
    p: &Project,
    k: usize,
    runs: u64,
    source: impl Fn() -> ScanSource,
    mut each: impl FnMut(&StationRecord),
) -> StationErrors {
    let mut out = StationErrors {
        task: p.tasks[k].id.clone(),
        condition: 0,
        position: Vec::new(),
        heading: Vec::new(),
        signed: Vec::new(),
    };
    for seed in 0..runs {
        let rec = Runner::new(p, source(), seed).step(k).unwrap();
        each(&rec);
        let t = rec.truth.as_ref().expect("simulated runs know the truth");
        out.condition = rec.condition;
        out.position.push(t.position_error.unwrap_or(f64::INFINITY));
        out.heading.push(t.heading_error.unwrap_or(f64::INFINITY));
        if let Some(e) = &rec.estimate {
            out.signed.push([e.x - t.pose.x, e.y - t.pose.y]);
        }
    }
    out
}

/// Per working condition (1 reflectors, 2 both, 3 walls): the bounds on the
/// median and 95th-percentile position error (mm) and the median heading error
/// (degrees). The targets are 2 mm, 5 mm and 0.05° (3 mm median at
/// condition 3); each bound is that or about 2× the worst station measured at
/// the condition, whichever is tighter (the measured values are with each site).
struct Limits {
    median_mm: [f64; 3],
    p95_mm: [f64; 3],
    heading_deg: [f64; 3],
}

/// Checks the targets at every station and prints the table; with
/// `resolution_deg`, on a lidar of that angular step instead of the site's.
fn check_site(name: &str, runs: impl Fn(&str) -> u64, resolution_deg: Option<f64>, limits: Limits) {
    let mut p = project(name);
    // The simulator builds every wall where it is drawn: these are the
    // figures against an exact drawing (tests/as_built.rs has the walls off it).
    p.tolerance.wall_mm = 0.0;
    if let Some(d) = resolution_deg {
        p.lidar.angular_resolution_deg = d;
    }
    let t0 = std::time::Instant::now();
    let stats: Vec<StationErrors> = (0..p.tasks.len())
        .map(|k| {
            monte_carlo(
                &p,
                k,
                runs(&p.tasks[k].id),
                || ScanSource::simulated(0.03, 1f64.to_radians()),
                |_| {},
            )
        })
        .collect();
    eprintln!("{name}: {:.1} s", t0.elapsed().as_secs_f64());
    let mut failures = Vec::new();
    let name = format!("{name} ({}° lidar)", p.lidar.angular_resolution_deg);
    eprintln!("{name}: station | condition | runs | median mm | p95 mm | median heading deg");
    for s in &stats {
        let (median, p95, heading) = (
            quantile(&s.position, 0.5),
            quantile(&s.position, 0.95),
            quantile(&s.heading, 0.5),
        );
        let b = bias(&s.signed);
        eprintln!(
            "{name}: {:>6} | {} | {} | {:.3} | {:.3} | {:.4} | bias {:.3} {:.3} mm = {:.2} {:.2} σ",
            s.task,
            s.condition,
            s.position.len(),
            median * 1e3,
            p95 * 1e3,
            heading.to_degrees(),
            b[0].0 * 1e3,
            b[1].0 * 1e3,
            b[0].1,
            b[1].1
        );
        // The bias: measured |mean| ≤ 0.26 mm (demo S1, 0.1°) and ≤ 0.28 σ
        // (demo S7, y; 100 runs: sampling error 0.1 σ).
        for (axis, (m, ratio)) in ["x", "y"].iter().zip(b) {
            if m.abs() > 0.00055 || ratio.abs() > 0.6 {
                failures.push(format!(
                    "{}: bias in {axis} {:.3} mm = {ratio:.2} σ",
                    s.task,
                    m * 1e3
                ));
            }
        }
        let c = usize::from(s.condition.clamp(1, 3)) - 1;
        if median > limits.median_mm[c] / 1e3 {
            failures.push(format!("{}: median {:.2} mm", s.task, median * 1e3));
        }
        if p95 > limits.p95_mm[c] / 1e3 {
            failures.push(format!("{}: p95 {:.2} mm", s.task, p95 * 1e3));
        }
        if heading > limits.heading_deg[c].to_radians() {
            failures.push(format!(
                "{}: median heading {:.4}°",
                s.task,
                heading.to_degrees()
            ));
        }
    }
    assert!(failures.is_empty(), "{name}: {failures:#?}");
}

/// Measured: b (1) 1.48 / 3.09 mm / 0.0250°; c–i (2) ≤ 1.47 / 3.61 mm /
/// 0.0382°; k (3) 0.46 / 1.36 mm / 0.0315°.
#[test]
fn seed_site_fused_is_within_millimetres_at_every_station() {
    let limits = Limits {
        median_mm: [2.0, 2.0, 0.9],
        p95_mm: [5.0, 5.0, 2.8],
        heading_deg: [0.05, 0.05, 0.05],
    };
    check_site("seed-site", |_| RUNS, None, limits);
}

/// On the paper's 0.17° lidar (the setting) ... Measured: S1 (1)
/// 1.28 / 2.73 mm / 0.0030°; condition 2 ≤ 0.74 / 1.82 mm / 0.0016°; S10, S11
/// (3) ≤ 0.36 / 0.89 mm / 0.0009°.
#[test]
fn demo_floor_fused_is_within_millimetres_at_every_station() {
    let limits = Limits {
        median_mm: [2.0, 1.5, 0.75],
        p95_mm: [5.0, 3.6, 1.8],
        heading_deg: [0.007, 0.0035, 0.002],
    };
    check_site("demo-floor", |_| RUNS, Some(0.17), limits);
}

/// ... and on the demo floor's own 0.1° lidar. Measured: S1 (1) 1.05 / 2.81 mm
/// / 0.0032°; condition 2 ≤ 0.60 / 1.43 mm / 0.0013°; S10 (3) 0.27 / 0.70 mm /
/// 0.0007°.
#[test]
fn demo_floor_fused_is_within_millimetres_on_its_own_lidar() {
    let limits = Limits {
        median_mm: [2.0, 1.3, 0.6],
        p95_mm: [5.0, 3.0, 1.4],
        heading_deg: [0.0065, 0.003, 0.0015],
    };
    check_site("demo-floor", |_| RUNS, None, limits);
}

/// A wall built 30 mm off the drawing (moved across its long side) either
/// moves `fused` by no more than 3 mm from the truth, or is flagged at that
/// station: left out of the match, or reported out of tolerance by the
/// as-built check. At each station the offset wall is the one with the most
/// scan points in a fault-free run (the one that pulls hardest); both sites,
/// 10 seeds per station.
///
/// At seed-site stations e and g the moved plate is one of two in view and the
/// fix rests on two reflectors: the fix and the walls disagree, and the plate's
/// own points at the reflector fix show it off (the result is DEGRADED, with a
/// note that a two-reflector fix cannot rule out a moved reflector). At i and k
/// (walls only) leaving the moved plate out finds the truth.
#[test]
fn a_wall_built_30_mm_off_the_drawing_does_not_pull_fused_or_is_flagged() {
    let mut failures = Vec::new();
    let mut checked = 0;
    for (site, stations) in [
        ("seed-site", &["e", "g", "i", "k"][..]),
        ("demo-floor", &["S4", "S8", "S10", "final"][..]),
    ] {
        let p = project(site);
        for &id in stations {
            let k = p.task_index(id).unwrap();
            let clean = Runner::new(&p, ScanSource::simulated(0.03, 1f64.to_radians()), 0)
                .step(k)
                .unwrap();
            let wall = clean
                .as_built
                .iter()
                .max_by_key(|d| d.points)
                .expect("a wall in view")
                .wall
                .clone();
            let scene = p.scene_at(k);
            let b = scene
                .walls
                .iter()
                .find(|w| w.id == wall)
                .unwrap()
                .geometry
                .aabb();
            let size = b.size();
            let offset = if size.x >= size.y {
                (0.0, 0.03, 0.0)
            } else {
                (0.03, 0.0, 0.0)
            };
            let source = || {
                let ScanSource::Simulate {
                    params,
                    max_offset_m,
                    max_heading_rad,
                    true_poses,
                    ..
                } = ScanSource::simulated(0.03, 1f64.to_radians())
                else {
                    unreachable!()
                };
                ScanSource::Simulate {
                    params,
                    max_offset_m,
                    max_heading_rad,
                    true_poses,
                    faults: SimFaults {
                        wall_offsets: [(wall.clone(), offset)].into(),
                        ..Default::default()
                    },
                }
            };
            let (mut flagged, mut worst_unflagged, mut worst_flagged) = (0, 0.0f64, 0.0f64);
            let runs = 10;
            for seed in 0..runs {
                let rec = Runner::new(&p, source(), seed).step(k).unwrap();
                let is_flagged = rec.walls_excluded.iter().any(|e| e.id == wall)
                    || rec.as_built.iter().any(|d| d.wall == wall && d.flagged);
                let e = rec
                    .truth
                    .as_ref()
                    .and_then(|t| t.position_error)
                    .unwrap_or(f64::INFINITY);
                checked += 1;
                if is_flagged {
                    flagged += 1;
                    worst_flagged = worst_flagged.max(e);
                    // Flagged and pulled: never a confident PASS.
                    if e > 0.003 && rec.verdict == plansight::verify::Verdict::Pass {
                        failures.push(format!(
                            "{site} {id} seed {seed}: wall {wall} flagged but fused {:.2} mm off and PASS",
                            e * 1e3
                        ));
                    }
                } else {
                    worst_unflagged = worst_unflagged.max(e);
                    if e > 0.003 {
                        failures.push(format!(
                            "{site} {id} seed {seed}: wall {wall} 30 mm off, not flagged, fused {:.2} mm off",
                            e * 1e3
                        ));
                    }
                }
            }
            eprintln!(
                "{site} {id}: wall {wall} moved {offset:?}: flagged in {flagged}/{runs} (worst error {:.2} mm), worst unflagged error {:.2} mm",
                worst_flagged * 1e3,
                worst_unflagged * 1e3
            );
        }
    }
    assert_eq!(checked, 80);
    assert!(failures.is_empty(), "{failures:#?}");
}
