//! Walls built off the drawing, as they always are: the pose and the walls'
//! offsets estimated together (`[tolerance] wall_mm`), on the demo floor and
//! the seed site, seeded Monte Carlo against the simulator's truth.

use plansight::geom::{Pose, pose};
use plansight::lidar::SimParams;
use plansight::pipeline::{Runner, ScanSource, SimFaults, StationRecord};
use plansight::plan::WallFrame;
use plansight::sequence::Project;
use plansight::verify::Verdict;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::BTreeMap;

/// The site with its walls as uncertain references: the default 10 mm and
/// 0.1° (the seed site's task file takes its lab plates as exact).
fn project(name: &str) -> Project {
    let mut p = Project::load(format!("{}/tasks/{name}.toml", env!("CARGO_MANIFEST_DIR"))).unwrap();
    p.tolerance.wall_mm = 10.0;
    p
}

/// Each wall's true offset in its own frame: (normal shift m, rotation rad).
type Truth = BTreeMap<String, (f64, f64)>;

/// The site as built: every wall shifted N(0, 8 mm) along its normal and
/// turned N(0, 0.1°), two of them 20–30 mm off.
fn built_off(p: &Project, seed: u64) -> (SimFaults, Truth) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let shift = Normal::new(0.0, 0.008).unwrap();
    let turn = Normal::new(0.0, 0.1f64.to_radians()).unwrap();
    let n = p.plan.walls.len();
    let far = [rng.random_range(0..n), rng.random_range(0..n)];
    let mut faults = SimFaults::default();
    let mut truth = Truth::new();
    for (i, w) in p.plan.walls.iter().enumerate() {
        let mut s: f64 = shift.sample(&mut rng);
        if far.contains(&i) {
            s = rng.random_range(0.020..0.030) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        }
        let th: f64 = turn.sample(&mut rng);
        let f = WallFrame::of(&w.geometry);
        faults
            .wall_offsets
            .insert(w.id.clone(), (s * f.normal.x, s * f.normal.y, th));
        truth.insert(w.id.clone(), (s, th));
    }
    (faults, truth)
}

/// True poses `off_m` from each plan (a seeded direction) and within 0.25°.
fn stops(p: &Project, seed: u64, off_m: f64) -> BTreeMap<String, Pose> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    (p.tasks.iter())
        .map(|t| {
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let r = if off_m > 0.0 {
                off_m
            } else {
                rng.random_range(0.0..0.005)
            };
            let th: f64 = rng.random_range(-0.25f64..0.25).to_radians();
            let pl = t.planned;
            let at = pose(
                pl.translation.x + r * a.cos(),
                pl.translation.y + r * a.sin(),
                pl.rotation.angle() + th,
            );
            (t.id.clone(), at)
        })
        .collect()
}

struct Run {
    records: Vec<StationRecord>,
    walls: Vec<plansight::verify::AsBuiltWall>,
    truth: Truth,
}

fn run(p: &Project, seed: u64, off_m: f64) -> Run {
    let (faults, truth) = built_off(p, seed);
    let src = ScanSource::Simulate {
        params: SimParams::default(),
        max_offset_m: 0.0,
        max_heading_rad: 0.0,
        true_poses: stops(p, seed, off_m),
        faults,
    };
    let mut r = Runner::new(p, src, seed);
    let records = (0..p.tasks.len()).map(|k| r.step(k).unwrap()).collect();
    let walls = r.as_built().walls(p, &p.tolerance);
    Run {
        records,
        walls,
        truth,
    }
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn said(r: &StationRecord) -> String {
    let mut s = format!("{} {}: ", r.task, r.verdict.name());
    s += &r.reasons.join("; ");
    for e in r.walls_excluded.iter().chain(&r.reflectors_excluded) {
        s += &format!(" | {}: {}", e.id, e.reason);
    }
    s
}

const SEEDS: std::ops::Range<u64> = 1..5;
/// Seeds for the statistics of the walls' offsets.
const NEES_SEEDS: std::ops::Range<u64> = 1..33;

#[test]
fn walls_off_the_drawing_never_fail_a_robot_on_its_mark() {
    for site in ["demo-floor", "seed-site"] {
        let p = project(site);
        let (mut errors, mut verdicts) = (Vec::new(), BTreeMap::<&str, usize>::new());
        let (mut misses, mut heading_misses) = (Vec::new(), Vec::new());
        for seed in SEEDS {
            for r in run(&p, seed, 0.0).records {
                *verdicts.entry(r.verdict.name()).or_default() += 1;
                assert!(
                    matches!(r.verdict, Verdict::Pass | Verdict::Degraded),
                    "{site}/{seed} {}",
                    said(&r)
                );
                let (Some(t), Some(e), Some(c)) = (&r.truth, &r.estimate, &r.covariance) else {
                    continue;
                };
                let err = [
                    e.x - t.pose.x,
                    e.y - t.pose.y,
                    plansight::geom::wrap_angle(e.theta - t.pose.theta),
                ];
                errors.push(err[0].hypot(err[1]));
                if (0..2).any(|i| err[i].abs() > 3.0 * c[i][i].sqrt()) {
                    misses.push(format!("{site}/{seed} {}: {err:?} {c:?}", r.task));
                }
                if err[2].abs() > 3.0 * c[2][2].sqrt() {
                    heading_misses.push(format!(
                        "{site}/{seed} {} {}: {:.4}° (σ {:.4}°)",
                        r.task,
                        r.verdict.name(),
                        err[2].to_degrees(),
                        c[2][2].sqrt().to_degrees()
                    ));
                }
            }
        }
        let (med, p95) = (quantile(&mut errors, 0.5), quantile(&mut errors, 0.95));
        println!(
            "{site}: {verdicts:?}; fused error median {:.2} mm, p95 {:.2} mm over {} stations; 3σ misses the truth in position at {}, in heading at {heading_misses:?}",
            med * 1e3,
            p95 * 1e3,
            errors.len(),
            misses.len()
        );
        assert!(med <= 0.002 && p95 <= 0.005, "{site}: {med} {p95}");
        assert!(
            misses.is_empty(),
            "3σ misses the truth:\n{}",
            misses.join("\n")
        );
        // Heading too, at the seed site's walls-only stations among plates
        // that abut and step apart as built.
        assert!(
            heading_misses.is_empty(),
            "3σ misses the truth in heading: {heading_misses:?}"
        );
    }
}

#[test]
fn the_walls_offsets_are_recovered() {
    for site in ["demo-floor", "seed-site"] {
        let p = project(site);
        let (mut en, mut er, mut nees) = (Vec::new(), Vec::new(), Vec::new());
        let mut sr = Vec::new();
        let (mut checks, mut misses) = (0, Vec::new());
        // The walls' errors at one station share its pose's error: many
        // seeds, so that their NEES is an average over many poses.
        for seed in NEES_SEEDS {
            let run = run(&p, seed, 0.0);
            // Every wall measured, from one station or more: its 3σ holds the
            // truth, in shift and in rotation.
            for w in &run.walls {
                let Some(&(s, th)) = run.truth.get(&w.id) else {
                    continue;
                };
                let (m, c) = (&w.estimate.mean, &w.estimate.covariance);
                for (i, t) in [(0, s), (2, th)] {
                    checks += 1;
                    if (m[i] - t).abs() > 3.0 * c[i][i].sqrt() {
                        misses.push(format!("{seed} {} [{i}] {:?}", w.id, w.stations));
                    }
                }
            }
            for w in run
                .walls
                .iter()
                .filter(|w| w.kind == "wall" && w.stations.len() >= 2)
            {
                let (s, th) = run.truth[&w.id];
                let e = [
                    w.estimate.mean[0] - s,
                    w.estimate.mean[1],
                    w.estimate.mean[2] - th,
                ];
                en.push(e[0].abs());
                er.push(e[2].abs());
                sr.push(w.estimate.covariance[2][2].sqrt());
                // The offset as handed over: normal shift and rotation, and
                // the along shift where an end was seen. Where none was, the
                // along shift is its prior's, and its error is the
                // simulator's choice (0), not the estimator's.
                let k: Vec<usize> = if w.along_mm.is_some() {
                    vec![0, 1, 2]
                } else {
                    vec![0, 2]
                };
                let c = nalgebra::DMatrix::from_fn(k.len(), k.len(), |i, j| {
                    w.estimate.covariance[k[i]][k[j]]
                });
                let v = nalgebra::DVector::from_iterator(k.len(), k.iter().map(|&i| e[i]));
                if let Some(ci) = c.try_inverse() {
                    nees.push(((&v.transpose() * ci * &v)[0], k.len() as f64));
                }
            }
        }
        // Per degree of freedom, scaled to 3: consistent is 3, the issue's
        // 2–4 is ±⅓ of it.
        let mean_nees =
            3.0 * nees.iter().map(|n| n.0).sum::<f64>() / nees.iter().map(|n| n.1).sum::<f64>();
        let (mn, mr) = (quantile(&mut en, 0.5), quantile(&mut er, 0.5));
        // What the walls' own σ expect of that median: 0.674σ for one wall.
        let expected_r = 0.674 * quantile(&mut sr, 0.5);
        println!(
            "{site}: {} walls seen from ≥ 2 stations; offset error median {:.2} mm, rotation {:.4}° (their σ expect {:.4}°); NEES {mean_nees:.2} (per 3 dof, over the components handed over)",
            en.len(),
            mn * 1e3,
            mr.to_degrees(),
            expected_r.to_degrees()
        );
        // The seed site's plates are 0.4–0.5 m long: one station gives their
        // rotation to about 0.2°, so it stays near its 0.1° prior.
        let (max_n, max_r) = match site {
            "seed-site" => (0.001, 0.08),
            _ => (0.001, 0.02),
        };
        assert!(mn <= max_n && mr.to_degrees() <= max_r, "{site}");
        // Gaussian and honest, 0.27 % of them would miss: at most 1 %.
        println!(
            "{site}: as built, 3σ misses the truth in {} of {checks}",
            misses.len()
        );
        assert!(
            misses.len() <= checks / 100,
            "{site}: as built, 3σ misses the truth: {misses:?} of {checks}"
        );
        let nees_range = 2.0..=4.0;
        assert!(nees_range.contains(&mean_nees), "{site}: NEES {mean_nees}");
    }
}

#[test]
fn stops_15_mm_off_fail_with_the_right_correction() {
    for site in ["demo-floor", "seed-site"] {
        let p = project(site);
        let (mut fails, mut n, mut worst) = (0, 0, 0.0f64);
        // Corrections beyond 3 mm of the truth: seen, and what the reported
        // covariances expect (the sum of each station's chance).
        let (mut beyond, mut expected) = (0, 0.0);
        for seed in SEEDS {
            for r in run(&p, seed, 0.015).records {
                n += 1;
                assert_ne!(r.verdict, Verdict::Pass, "{site}/{seed} {}", said(&r));
                if r.verdict != Verdict::Fail {
                    continue;
                }
                fails += 1;
                let t = r.truth.as_ref().unwrap().pose;
                let c = r.correction.unwrap();
                let truth = pose(t.x, t.y, t.theta).inverse()
                    * pose(r.planned.x, r.planned.y, r.planned.theta);
                let miss = (c.dx - truth.translation.x).hypot(c.dy - truth.translation.y);
                worst = worst.max(miss);
                beyond += usize::from(miss > 0.003);
                expected += chance_beyond(r.covariance.as_ref().unwrap(), 0.003);
                // The seed site: a 10 mm lidar, fixes from two reflectors 2 m apart.
                let bound = if site == "seed-site" { 0.005 } else { 0.003 };
                assert!(
                    miss <= bound,
                    "{site}/{seed} {}: correction {:.1} mm off",
                    r.task,
                    miss * 1e3
                );
            }
        }
        println!(
            "{site}: {fails}/{n} stations 15 mm off FAIL, the rest DEGRADED; corrections within {:.2} mm of the truth; beyond 3 mm: {beyond}, the covariances expect {expected:.1}",
            worst * 1e3
        );
        assert!(fails * 2 >= n, "{site}: only {fails}/{n} FAIL");
        // Honest in the tail too: no more misses than a Poisson count of that
        // mean would give at 3σ.
        assert!(
            beyond as f64 <= expected + 3.0 * expected.sqrt() + 1.0,
            "{site}: {beyond} corrections beyond 3 mm, {expected:.1} expected"
        );
    }
}

/// The chance that a position error of covariance `c` (the x, y block) lies
/// beyond `r` metres: seeded samples along its principal axes.
fn chance_beyond(c: &[[f64; 3]; 3], r: f64) -> f64 {
    let m = nalgebra::Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
    let e = m.symmetric_eigen();
    let (a, b) = (
        e.eigenvalues[0].max(0.0).sqrt(),
        e.eigenvalues[1].max(0.0).sqrt(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = 20_000;
    let out = (0..n)
        .filter(|_| {
            let (u, v): (f64, f64) = (
                rand_distr::StandardNormal.sample(&mut rng),
                rand_distr::StandardNormal.sample(&mut rng),
            );
            (a * u).hypot(b * v) > r
        })
        .count();
    out as f64 / n as f64
}

/// `plansight run --walls-off-mm` writes as-built.json and as-built.dxf; the
/// DXF reads back with `plansight inspect` and with Python ezdxf, the drawing's
/// own entities unchanged and each measured wall on layer AS-BUILT, green
/// within tolerance and red beyond.
#[test]
fn run_hands_over_the_walls_as_built() {
    use std::process::Command;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let bin = env!("CARGO_BIN_EXE_plansight");
    let tasks = format!("{}/tasks/demo-floor.toml", env!("CARGO_MANIFEST_DIR"));
    let run = Command::new(bin)
        .args([
            "run",
            &tasks,
            "--walls-off-mm",
            "8",
            "--walls-off-deg",
            "0.1",
            "--quiet",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        run.status.code().is_some_and(|c| c <= 1),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("as-built.json")).unwrap()).unwrap();
    let walls = json["walls"].as_array().unwrap();
    assert!(walls.len() >= 20, "{} walls", walls.len());
    for w in walls {
        let s = w["offset_sigma_mm"].as_f64().unwrap();
        assert!(s > 0.0 && s < 10.0, "{w}");
        assert!(!w["stations"].as_array().unwrap().is_empty());
    }
    // The report shows them: the exaggerated picture and one row per wall.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Walls as built") && html.contains("20× exaggerated"));
    let table = &html[html.find("id=\"as-built-walls\"").unwrap()..];
    let table = &table[..table.find("</table>").unwrap()];
    assert_eq!(table.matches("<tr>").count(), walls.len() + 1);
    let dxf = out.join("as-built.dxf");
    let inspect = Command::new(bin).arg("inspect").arg(&dxf).output().unwrap();
    let text = String::from_utf8_lossy(&inspect.stdout);
    assert!(inspect.status.success(), "{text}");
    assert!(text.contains("AS-BUILT"), "{text}");
    let has_ezdxf = Command::new("python3")
        .args(["-c", "import ezdxf"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_ezdxf {
        plansight_skip("python3 with ezdxf is absent (pip install ezdxf==1.4.5; .ci/run does)");
        return;
    }
    let read = |path: &std::path::Path| -> serde_json::Value {
        let script = format!("{}/tests/as_built_dxf_check.py", env!("CARGO_MANIFEST_DIR"));
        let o = Command::new("python3")
            .arg(script)
            .arg(path)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let copy = read(&dxf);
    let original = read(&project("demo-floor").plan.path);
    // The drawing's own entities are all there, layer by layer.
    for (layer, n) in original["layers"].as_object().unwrap() {
        assert_eq!(&copy["layers"][layer], n, "layer {layer}");
    }
    // One outline and one label per measured wall, coloured by its verdict.
    let polylines = copy["polylines"].as_array().unwrap();
    assert_eq!(polylines.len(), walls.len());
    assert_eq!(copy["texts"].as_array().unwrap().len(), walls.len());
    let red = polylines.iter().filter(|p| p["color"] == 1).count();
    let beyond = walls
        .iter()
        .filter(|w| w["within_tolerance"] == false)
        .count();
    assert_eq!(red, beyond);
    assert!(polylines.iter().all(|p| p["color"] == 1 || p["color"] == 3));
}

/// A test cannot run: under PLANSIGHT_STRICT=1 a failure, else a printed skip.
fn plansight_skip(reason: &str) {
    assert!(
        std::env::var("PLANSIGHT_STRICT").map_or(true, |v| v != "1"),
        "PLANSIGHT_STRICT=1 and {reason}: the test cannot run"
    );
    eprintln!("skipped: {reason}");
}

/// A wall left out as off-plan stands off in truth: beyond 1.5× its
/// tolerance in shift or in rotation. (The test is for 2.5σ on what the scans
/// could move a wall within it: a false flag needs an error of a whole σ.)
#[test]
fn walls_flagged_off_plan_are_off() {
    for site in ["demo-floor", "seed-site"] {
        let p = project(site);
        let (mut flagged, mut wrong) = (0, Vec::new());
        for seed in SEEDS {
            let run = run(&p, seed, 0.0);
            for w in run.walls.iter().filter(|w| w.left_out) {
                flagged += 1;
                let (s, th) = run.truth[&w.id];
                if s.abs() < 0.015 && th.abs().to_degrees() < 0.15 {
                    wrong.push(format!(
                        "{seed} {}: {:.1} mm {:.3}° in truth",
                        w.id,
                        s * 1e3,
                        th.to_degrees()
                    ));
                }
            }
        }
        println!("{site}: {flagged} walls flagged off-plan, {wrong:?} of them within tolerance");
        assert!(
            flagged >= 2,
            "{site}: the walls 20–30 mm off are never found"
        );
        assert!(wrong.is_empty(), "{site}: {wrong:?}");
    }
}

/// Walls built exactly where drawn are never flagged off-plan, at any
/// station of either site taken on its own (the map empty: every wall at its
/// tolerance prior, the rotations of short plates barely resolved).
#[test]
fn walls_where_drawn_are_never_flagged() {
    for site in ["demo-floor", "seed-site"] {
        let p = project(site);
        let mut flagged = Vec::new();
        for k in 0..p.tasks.len() {
            for seed in 0..20 {
                let src = ScanSource::simulated(0.005, 0.25f64.to_radians());
                let r = Runner::new(&p, src, seed).step(k).unwrap();
                for e in r
                    .walls_excluded
                    .iter()
                    .filter(|e| e.reason.contains("tolerance"))
                {
                    flagged.push(format!("{seed} {} {}: {}", r.task, e.id, e.reason));
                }
            }
        }
        assert!(flagged.is_empty(), "{site}: {flagged:#?}");
    }
}
