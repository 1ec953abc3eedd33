//! Where a run's scans come from: the simulator (with the as-built faults it
//! may be told of), a folder of CSV scans, or scans already read from a bag.

use super::{Scan, ScanFileError, SimParams, draw_true_pose, read_scan_csv, simulate_scan};
use crate::geom::{Point, Pose, pose};
use crate::plan::{Fixed, Geometry, Reflector, Source, WallFrame};
use crate::sequence::{Project, Scene};
use crate::visibility::SceneCaster;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

/// The simulator's as-built scene of one build state, cast from scan after
/// scan while no wall goes up ([`ScanSource::scan_for_cached`]): the walls
/// standing at task k are the first `Project::standing_count(k)` of the last
/// task's, so that count names the state.
#[derive(Clone, Debug, Default)]
pub struct SimSceneCache {
    state: Option<(usize, Arc<SceneCaster>)>,
}

/// Differences between the drawing and what was really built, for simulated
/// runs: the simulator sees the as-built site, the localizer the drawing.
#[derive(Clone, Debug, Default)]
pub struct SimFaults {
    /// Walls built off-plan: id → (dx, dy metres, dθ radians about the wall's centre).
    pub wall_offsets: BTreeMap<String, (f64, f64, f64)>,
    /// Reflectors that are not on site.
    pub missing_reflectors: Vec<String>,
    /// Reflectors standing elsewhere than drawn: id → (dx, dy) metres.
    pub moved_reflectors: BTreeMap<String, (f64, f64)>,
    /// Bright things that are not reflectors (a hi-vis vest): centre, diameter.
    pub ghost_reflectors: Vec<(Point, f64)>,
    /// Unplanned obstacles (a pallet): closed outlines, metres.
    pub obstacles: Vec<Vec<Point>>,
    /// Walls of the drawing that are not built yet although the sequence says so.
    pub walls_not_built: Vec<String>,
}

/// Where scans come from.
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant)] // built once per run
pub enum ScanSource {
    /// The lidar simulator, from true poses drawn off the plan.
    Simulate {
        /// Noise model.
        params: SimParams,
        /// True poses lie within this distance of the plan, metres.
        max_offset_m: f64,
        /// ... and this heading error, radians.
        max_heading_rad: f64,
        /// True poses given explicitly for some tasks (task id → pose).
        true_poses: BTreeMap<String, Pose>,
        /// As-built differences from the drawing.
        faults: SimFaults,
    },
    /// `DIR/<task-id>.csv`.
    CsvDir(PathBuf),
    /// Scans already read (e.g. from a bag), one per task in order.
    Given(Vec<Scan>),
}

impl ScanSource {
    /// The simulator, true poses up to `max_offset_m` and `max_heading_rad` off the plan.
    pub fn simulated(max_offset_m: f64, max_heading_rad: f64) -> ScanSource {
        ScanSource::Simulate {
            params: SimParams::default(),
            max_offset_m,
            max_heading_rad,

            true_poses: BTreeMap::new(),
            faults: SimFaults::default(),
        }
    }

    /// This simulator with these as-built faults (e.g. [`SiteClutter::faults`](super::SiteClutter::faults));
    /// other sources are returned unchanged.
    pub fn with_faults(mut self, faults: SimFaults) -> ScanSource {
        if let ScanSource::Simulate { faults: f, .. } = &mut self {
            *f = faults;
        }
        self
    }

    /// A short description for reports and the log header.
    pub fn describe(&self) -> String {
        match self {
            ScanSource::Simulate { .. } => "simulated".into(),
            ScanSource::CsvDir(d) => format!("csv:{}", d.display()),
            ScanSource::Given(v) => format!("given:{}", v.len()),
        }
    }

    /// The scan of task k of `project` (drawn with the run's `seed`), where it
    /// came from, and the true pose when simulated (the robot's; the scan is
    /// cast from its lidar, `[lidar] mount`).
    pub fn scan_for(
        &self,
        project: &Project,
        seed: u64,
        k: usize,
    ) -> Result<(Scan, String, Option<Pose>), SourceError> {
        self.scan_for_cached(project, seed, k, &mut SimSceneCache::default())
    }

    /// [`scan_for`](Self::scan_for), the simulator's scene and its ray
    /// caster kept in `cache` for the next task of the same build state.
    pub fn scan_for_cached(
        &self,
        project: &Project,
        seed: u64,
        k: usize,
        cache: &mut SimSceneCache,
    ) -> Result<(Scan, String, Option<Pose>), SourceError> {
        let task = &project.tasks[k];
        match self {
            ScanSource::Simulate {
                params,
                max_offset_m,
                max_heading_rad,
                true_poses,
                faults,
            } => {
                let s = task_seed(seed, k);
                let truth = true_poses.get(&task.id).copied().unwrap_or_else(|| {
                    draw_true_pose(&task.planned, *max_offset_m, *max_heading_rad, s)
                });
                let standing = project.standing_count(k);
                let caster = match &cache.state {
                    Some((n, c)) if *n == standing => Arc::clone(c),
                    _ => {
                        let c = Arc::new(SceneCaster::new(&faults.apply(project.scene_at(k))));
                        cache.state = Some((standing, Arc::clone(&c)));
                        c
                    }
                };
                // The truth is the robot's; the scan is cast from its lidar.
                let at = project.lidar.lidar_pose(&truth);
                let sim = simulate_scan(&caster, &at, &project.lidar, params, s);
                Ok((sim.scan, "simulated".into(), Some(truth)))
            }
            ScanSource::CsvDir(dir) => {
                let p = dir.join(format!("{}.csv", task.id));
                Ok((read_scan_csv(&p)?, p.display().to_string(), None))
            }
            ScanSource::Given(v) => {
                let s = v
                    .get(k)
                    .cloned()
                    .ok_or_else(|| SourceError::NoScan(task.id.clone()))?;
                Ok((s, "given".into(), None))
            }
        }
    }
}

impl SimFaults {
    /// Every wall of `walls` built off its drawn line, as walls are: shifted
    /// along its normal by N(0, `shift_sigma_m`) and turned about its centre
    /// by N(0, `turn_sigma_rad`), seeded. Returns the faults and each wall's
    /// true (normal shift, rotation) in its own frame ([`WallFrame`]).
    pub fn walls_built_off(
        walls: &[crate::plan::Wall],
        shift_sigma_m: f64,
        turn_sigma_rad: f64,
        seed: u64,
    ) -> (SimFaults, BTreeMap<String, (f64, f64)>) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xa5_b1_17);
        let shift = Normal::new(0.0, shift_sigma_m.max(0.0)).ok();
        let turn = Normal::new(0.0, turn_sigma_rad.max(0.0)).ok();
        let mut faults = SimFaults::default();
        let mut truth = BTreeMap::new();
        for w in walls {
            let s = shift.map_or(0.0, |d| d.sample(&mut rng));
            let th = turn.map_or(0.0, |d| d.sample(&mut rng));
            let f = WallFrame::of(&w.geometry);
            (faults.wall_offsets).insert(w.id.clone(), (s * f.normal.x, s * f.normal.y, th));
            truth.insert(w.id.clone(), (s, th));
        }
        (faults, truth)
    }

    /// The as-built site the simulator sees in place of the drawn `scene`.
    pub fn apply(&self, mut scene: Scene) -> Scene {
        let faults = self;
        scene
            .walls
            .retain(|w| !faults.walls_not_built.contains(&w.id));
        for w in &mut scene.walls {
            if let Some(&(dx, dy, dth)) = faults.wall_offsets.get(&w.id) {
                let c = w.geometry.aabb();
                let c = Point::new((c.min.x + c.max.x) / 2.0, (c.min.y + c.max.y) / 2.0);
                let t = pose(dx, dy, 0.0)
                    * Pose::translation(c.x, c.y)
                    * pose(0.0, 0.0, dth)
                    * Pose::translation(-c.x, -c.y);
                if let Geometry::Polyline { points, .. } = &mut w.geometry {
                    points.iter_mut().for_each(|p| *p = t * *p);
                }
            }
        }
        scene
            .reflectors
            .retain(|r| !faults.missing_reflectors.contains(&r.id));
        for r in &mut scene.reflectors {
            if let Some(&(dx, dy)) = faults.moved_reflectors.get(&r.id) {
                r.center += crate::geom::Vec2::new(dx, dy);
            }
        }
        for (i, (c, d)) in faults.ghost_reflectors.iter().enumerate() {
            scene.reflectors.push(Reflector {
                id: format!("ghost{}", i + 1),
                source: Source {
                    layer: "(simulated fault)".into(),
                    handle: String::new(),
                },
                center: *c,
                diameter: *d,
                sigma_m: None,
            });
        }
        for (i, o) in faults.obstacles.iter().enumerate() {
            scene.fixed.push(Fixed {
                id: format!("obstacle{}", i + 1),
                source: Source {
                    layer: "(simulated fault)".into(),
                    handle: String::new(),
                },
                geometry: Geometry::Polyline {
                    points: o.clone(),
                    closed: true,
                },
            });
        }
        scene
    }
}

/// Why a source has no scan for a task.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    /// A scan file could not be read.
    #[error(transparent)]
    Scan(#[from] ScanFileError),
    /// Fewer scans were given than there are tasks.
    #[error("no scan for task `{0}`")]
    NoScan(String),
}

/// The seed of task k's random draws: independent per task, so one station's
/// scan never depends on how many draws another used.
pub fn task_seed(seed: u64, k: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(k as u64 + 1)
        .rotate_left(17)
}
