//! `mapping`: where the reflectors really stand, measured by the robot
//! (`plansight map-reflectors`, issue 24).
//!
//! one scan per station → each station localized as in a run (its walls fix
//! the pose without the reflectors) → detections associated with the drawn or
//! surveyed reflectors → one joint adjustment of every station pose and every
//! reflector position ([`adjust`]) → per reflector its position, covariance,
//! and whether it is fixed.
//!
//! # Anchors
//! The surveyed reflectors (their σ) and, through each station's wall fit,
//! the walls and fixed structures standing at that station. The drawn
//! positions are weak priors (σ = `[tolerance] reflector_mm`). Walls built
//! off-plan are left out by the wall fit's own robust exclusion.
//!
//! # Units
//! Metres and radians, drawing frame.

mod adjust;
mod report;
mod write;

pub use adjust::{Adjustment, ReflectorPrior, Sighting, StationInput, adjust};
pub use write::{MAPPED_LAYER, write_mapped_dxf};

use crate::geom::{Point, Pose};
use crate::lidar::Scan;
use crate::pipeline::{StationParams, estimate_scan};
use crate::sequence::Project;
use nalgebra::{Matrix2, Matrix3};
use serde::Serialize;

/// Settings of the mapping.
#[derive(Clone, Debug, PartialEq)]
pub struct MapParams {
    /// σ of a drawn position (the mounting tolerance), metres.
    pub drawn_sigma_m: f64,
    /// A detection further than this from every reflector (at the station's
    /// starting pose) is not one of them, metres.
    pub gate_m: f64,
    /// A sighting whose χ² (2 dof) exceeds this after the adjustment is left
    /// out and the adjustment redone (a ghost, a wrong association).
    pub chi2_gate: f64,
    /// Fewest stations a reflector must be seen from to be written.
    pub min_stations: usize,
    /// A reflector whose σ along its weakest direction is above this share of
    /// its prior σ is not fixed there by the scans (only its prior holds it).
    pub unfixed_share: f64,
    /// Iteration cap of the adjustment.
    pub max_iterations: usize,
    /// Least redundancy of the sightings for their variance factor to be
    /// estimated and applied (its relative σ is √(2/r): 22 % at 40).
    pub min_vce_redundancy: f64,
}

/// Re-adjustments with the sightings' variance factor (it settles in 2–3).
const VCE_ITERATIONS: usize = 4;

impl MapParams {
    /// Defaults for `project`: the drawn σ from `[tolerance] reflector_mm`,
    /// a gate of 4 of those σ (at least 0.25 m).
    pub fn for_project(project: &Project) -> MapParams {
        let drawn_sigma_m = project.tolerance.reflector_mm / 1000.0;
        MapParams {
            drawn_sigma_m,
            gate_m: (4.0 * drawn_sigma_m).max(0.25),
            chi2_gate: 13.8,
            min_stations: 2,
            unfixed_share: 0.5,
            max_iterations: 50,
            min_vce_redundancy: 40.0,
        }
    }
}

/// What became of a reflector.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum MapStatus {
    /// Mapped: its position and σ come from the scans.
    Mapped,
    /// Surveyed: an anchor, written as surveyed.
    Surveyed,
    /// No station saw it.
    NotSeen,
    /// Seen from fewer stations than [`MapParams::min_stations`].
    TooFewStations,
    /// Seen, but one direction is held only by its prior.
    DirectionNotFixed {
        /// σ along that direction, metres.
        sigma_m: f64,
        /// The direction (unit vector, drawing frame).
        direction: [f64; 2],
    },
}

impl MapStatus {
    /// A short word for the table.
    pub fn word(&self) -> &'static str {
        match self {
            MapStatus::Mapped => "mapped",
            MapStatus::Surveyed => "surveyed",
            MapStatus::NotSeen => "not seen",
            MapStatus::TooFewStations => "too few stations",
            MapStatus::DirectionNotFixed { .. } => "direction not fixed",
        }
    }

    /// True when the reflector goes into `reflectors.csv`.
    pub fn written(&self) -> bool {
        matches!(self, MapStatus::Mapped | MapStatus::Surveyed)
    }
}

/// One reflector's outcome.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MappedReflector {
    /// Id.
    pub id: String,
    /// Where the drawing puts it, metres; `None` for one only the survey has.
    pub drawn: Option<Point>,
    /// The prior the adjustment started from (surveyed, else drawn), metres.
    pub prior: Point,
    /// σ of that prior, metres.
    pub prior_sigma_m: f64,
    /// The adjusted position, metres; `None` when not seen.
    pub position: Option<Point>,
    /// Its covariance, m².
    pub covariance: Option<Matrix2<f64>>,
    /// σ written: along its weakest direction (√ of the larger eigenvalue),
    /// metres; for a surveyed reflector its survey σ.
    pub sigma_m: Option<f64>,
    /// Stations whose detections of it were used.
    pub stations: usize,
    /// Mapped, surveyed, or why not.
    pub status: MapStatus,
}

impl MappedReflector {
    /// The position written, when written: surveyed as surveyed, mapped as adjusted.
    pub fn written_position(&self) -> Option<Point> {
        match self.status {
            MapStatus::Surveyed => Some(self.prior),
            MapStatus::Mapped => self.position,
            _ => None,
        }
    }

    /// Offset of the written (else adjusted) position from the drawn one, metres.
    pub fn offset(&self) -> Option<crate::geom::Vec2> {
        let at = self.written_position().or(self.position)?;
        Some(at - self.drawn?)
    }
}

/// What the mapping made of one station.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StationUse {
    /// Task id.
    pub task: String,
    /// Reflectors whose detections were used.
    pub reflectors: Vec<String>,
    /// Bright detections not near any reflector (ghosts, or a reflector
    /// neither drawn nor surveyed).
    pub unmatched: usize,
    /// True when the walls fixed the pose (a prior in the adjustment).
    pub walls_prior: bool,
    /// The adjusted pose (the robot's), when the station took part.
    pub pose: Option<crate::geom::PoseXYT>,
}

/// The outcome of a mapping.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReflectorMap {
    /// Per reflector, in the plan's order.
    pub reflectors: Vec<MappedReflector>,
    /// Per station, in task order.
    pub stations: Vec<StationUse>,
    /// Sightings used.
    pub sightings: usize,
    /// Sightings left out as inconsistent (χ² above the gate).
    pub rejected: usize,
    /// χ² / dof of the adjustment (1 when every covariance is right), after
    /// the sightings' variance factor; the covariances are scaled up by it
    /// when above 1.
    pub reduced_chi2: Option<f64>,
    /// What the sightings' covariances were scaled by, estimated from their
    /// own residuals (χ² over redundancy), when their redundancy is at least
    /// [`MapParams::min_vce_redundancy`].
    pub sightings_variance_factor: Option<f64>,
    /// Why there is no adjustment, when there is none.
    pub failure: Option<String>,
}

/// A station as `check` predicts it from the drawing, for [`predict_map`].
#[derive(Clone, Debug, PartialEq)]
pub struct PredictedStation {
    /// The planned pose.
    pub planned: Pose,
    /// Fisher information of the pose from the standing walls and fixed
    /// structures (1/m², 1/rad²).
    pub wall_information: Matrix3<f64>,
    /// Each reflector it will see (index into the plan's reflectors) with
    /// the information of its centre, robot frame (1/m²).
    pub centres: Vec<(usize, Matrix2<f64>)>,
}

/// The mapping's accuracy predicted before any scan: the same adjustment on
/// the noise-free sightings the stations will make, with the covariances
/// their Fisher information gives. Its σ and statuses are what
/// [`map_reflectors`] should deliver; the positions are the priors.
pub fn predict_map(
    project: &Project,
    stations: &[PredictedStation],
    params: &MapParams,
) -> ReflectorMap {
    let priors = reflector_priors(project, params);
    let mut inputs = Vec::with_capacity(stations.len());
    let mut uses = Vec::with_capacity(stations.len());
    for (st, task) in stations.iter().zip(&project.tasks) {
        // A free direction of the walls (a corridor) leaves no pose prior,
        // as the wall fit's `unconstrained` does in a run.
        let prior = st
            .wall_information
            .try_inverse()
            .filter(|c| (0..3).all(|i| c[(i, i)] > 0.0 && c[(i, i)] < 1.0))
            .map(|c| (st.planned, c));
        let sightings = (st.centres.iter())
            .filter_map(|&(j, info)| {
                let m = st.planned.inverse_transform_point(&priors.get(j)?.center);
                Some(Sighting {
                    reflector: j,
                    center: m,
                    covariance: info.try_inverse()?,
                })
            })
            .collect();
        uses.push(StationUse {
            task: task.id.clone(),
            reflectors: Vec::new(),
            unmatched: 0,
            walls_prior: prior.is_some(),
            pose: None,
        });
        inputs.push(StationInput {
            init: st.planned,
            prior,
            sightings,
        });
    }
    // Noise-free sightings have no residuals to estimate a variance factor
    // from: the prediction takes their covariances as they are.
    let params = MapParams {
        min_vce_redundancy: f64::INFINITY,
        ..params.clone()
    };
    solve(project, inputs, uses, priors, &params)
}

/// Each reflector's prior: surveyed (its σ) or drawn (the mounting tolerance).
fn reflector_priors(project: &Project, params: &MapParams) -> Vec<ReflectorPrior> {
    (project.plan.reflectors.iter())
        .map(|r| ReflectorPrior {
            center: r.center,
            sigma_m: r.sigma_m.unwrap_or(params.drawn_sigma_m),
        })
        .collect()
}

/// Maps the reflectors of `project` from one scan per task (`scans[k]` taken
/// at task k's station). Never panics; a reflector nothing fixes is reported,
/// not guessed.
pub fn map_reflectors(project: &Project, scans: &[Scan], params: &MapParams) -> ReflectorMap {
    let lidar = &project.lidar;
    let station_params = StationParams::new(lidar, &project.tolerance);
    let priors = reflector_priors(project, params);

    // Per station: its starting pose, its walls' pose, its sightings (plan indices).
    let mut inputs: Vec<StationInput> = Vec::new();
    let mut uses: Vec<StationUse> = Vec::new();
    for (k, task) in project.tasks.iter().enumerate() {
        let mut use_ = StationUse {
            task: task.id.clone(),
            reflectors: Vec::new(),
            unmatched: 0,
            walls_prior: false,
            pose: None,
        };
        let Some(scan) = scans.get(k) else {
            uses.push(use_);
            inputs.push(StationInput {
                init: lidar.lidar_pose(&task.planned),
                prior: None,
                sightings: Vec::new(),
            });
            continue;
        };
        let scene = project.scene_at(k);
        let est = estimate_scan(&scene, &[], scan, &task.planned, lidar, &station_params);
        let walls = est.wall_estimate.estimate.as_ref();
        let prior = walls
            .filter(|_| est.wall_estimate.unconstrained == 0)
            .map(|e| (e.pose, e.covariance));
        // The station poses of the adjustment are the lidar's: its detections
        // are in its frame (the same as the robot's without a mount).
        let init: Pose = (est.lidar_estimate.as_ref())
            .or(walls)
            .or(est.reflector_estimate.as_ref())
            .map_or(lidar.lidar_pose(&task.planned), |e| e.pose);
        let sightings = associate(
            &est.reflectors.detections,
            &est.reflectors.centre_extra,
            &priors,
            &init,
            params.gate_m,
        );
        use_.unmatched = est.reflectors.detections.len() - sightings.len();
        use_.walls_prior = prior.is_some();
        uses.push(use_);
        inputs.push(StationInput {
            init,
            prior,
            sightings,
        });
    }
    solve(project, inputs, uses, priors, params)
}

/// Each detection's nearest reflector within `gate_m` of it at `init`; a
/// reflector takes only its nearest detection.
fn associate(
    detections: &[crate::landmarks::Detection],
    extra: &[Matrix2<f64>],
    priors: &[ReflectorPrior],
    init: &Pose,
    gate_m: f64,
) -> Vec<Sighting> {
    let mut best: Vec<Option<(f64, usize)>> = vec![None; priors.len()];
    for (d, det) in detections.iter().enumerate() {
        let w = init * det.center;
        let nearest = (priors.iter().enumerate())
            .map(|(j, p)| (j, (p.center - w).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((j, dist)) = nearest
            && dist <= gate_m
            && best[j].is_none_or(|(b, _)| dist < b)
        {
            best[j] = Some((dist, d));
        }
    }
    (best.iter().enumerate())
        .filter_map(|(j, b)| {
            let (_, d) = (*b)?;
            let det = &detections[d];
            Some(Sighting {
                reflector: j,
                center: det.center,
                covariance: det.covariance + extra.get(d).copied().unwrap_or_else(Matrix2::zeros),
            })
        })
        .collect()
}

/// The adjustment over the stations and reflectors that were seen, with the
/// inconsistent sightings removed one at a time, and its verdict per reflector.
fn solve(
    project: &Project,
    mut inputs: Vec<StationInput>,
    mut uses: Vec<StationUse>,
    priors: Vec<ReflectorPrior>,
    params: &MapParams,
) -> ReflectorMap {
    let plan = &project.plan;
    let mut rejected = 0;
    let mut outcome = None;
    // What the sightings' covariances have been scaled by (see below), when
    // their redundancy let it be estimated.
    let mut factor = None;
    let mut failure = None;
    loop {
        // A station with no wall prior and a single sighting has a pose
        // nothing fixes (2 equations, 3 unknowns): its sighting cannot count.
        for st in &mut inputs {
            if st.prior.is_none() && st.sightings.len() < 2 {
                st.sightings.clear();
            }
        }
        // Only what was seen takes part: an unseen reflector or a station
        // that saw none adds unknowns and nothing to fix them.
        let mut seen: Vec<usize> = (inputs.iter())
            .flat_map(|s| s.sightings.iter().map(|o| o.reflector))
            .collect();
        seen.sort_unstable();
        seen.dedup();
        if seen.is_empty() {
            failure = Some("no station saw any reflector".to_string());
            break;
        }
        let index = |j: usize| seen.binary_search(&j).ok();
        let active: Vec<usize> = (0..inputs.len())
            .filter(|&s| !inputs[s].sightings.is_empty())
            .collect();
        let mut sub_stations: Vec<StationInput> = (active.iter())
            .map(|&s| {
                let mut st = inputs[s].clone();
                for o in &mut st.sightings {
                    o.reflector = index(o.reflector).unwrap_or(0);
                }
                st
            })
            .collect();
        let sub_priors: Vec<ReflectorPrior> = seen.iter().map(|&j| priors[j].clone()).collect();
        let Some(mut a) = adjust(&sub_stations, &sub_priors, params.max_iterations) else {
            failure = Some("the adjustment is singular (a pose or reflector nothing fixes)".into());
            break;
        };
        // The detection covariance is conservative on purpose: a single fit
        // from few beams has heavy tails, and its covariance covers them
        // (landmarks::circle_fit), so across the beam it overstates the
        // typical scatter of a fit from 5 beams or more by some 20 % in
        // variance. Over many sightings the tails average out and the
        // adjustment's own residuals tell the level: the sightings' χ² over
        // their redundancy (free of the priors' weights), applied both ways
        // once the redundancy makes it a good estimate, and re-adjusted
        // until it settles (variance component estimation).
        for _ in 0..VCE_ITERATIONS {
            // Only down: a factor above 1 may be an outlier the χ² gate
            // below has still to take out, and scaled up, it would hide;
            // what remains above 1 after the gate scales the result up.
            let Some(f) = a.sightings.variance_factor().map(|f| f.min(1.0)) else {
                break;
            };
            if a.sightings.redundancy < params.min_vce_redundancy {
                break;
            }
            if (f - 1.0).abs() < 0.01 {
                factor.get_or_insert(1.0);
                break;
            }
            for o in sub_stations.iter_mut().flat_map(|s| &mut s.sightings) {
                o.covariance *= f;
            }
            let Some(next) = adjust(&sub_stations, &sub_priors, params.max_iterations) else {
                break;
            };
            a = next;
            *factor.get_or_insert(1.0) *= f;
            for (&s, sub) in active.iter().zip(&sub_stations) {
                inputs[s].sightings = (inputs[s].sightings.iter().zip(&sub.sightings))
                    .map(|(o, scaled)| Sighting {
                        covariance: scaled.covariance,
                        ..o.clone()
                    })
                    .collect();
            }
        }
        let worst = (a.chi2.iter().enumerate())
            .flat_map(|(s, v)| v.iter().enumerate().map(move |(o, c)| (s, o, *c)))
            .max_by(|x, y| x.2.total_cmp(&y.2));
        match worst {
            Some((s, o, c)) if c > params.chi2_gate => {
                inputs[active[s]].sightings.remove(o);
                rejected += 1;
            }
            _ => {
                outcome = Some((a, seen, active));
                break;
            }
        }
    }

    let drawn_of = |i: usize| {
        let r = &plan.reflectors[i];
        match plan.survey.iter().find(|s| s.id == r.id) {
            Some(s) => s.drawn,
            None => Some(r.center),
        }
    };
    let count = |j: usize| {
        (inputs.iter())
            .filter(|s| s.sightings.iter().any(|o| o.reflector == j))
            .count()
    };
    let mut map = ReflectorMap {
        reflectors: Vec::new(),
        stations: Vec::new(),
        sightings: inputs.iter().map(|s| s.sightings.len()).sum(),
        rejected,
        reduced_chi2: None,
        sightings_variance_factor: factor,
        failure,
    };
    let (a, seen, active) = outcome.unwrap_or_default();
    // The detections' covariances may understate their scatter; the
    // positions must not claim more than the stations agree on.
    let scale = if a.dof > 0 {
        let r = a.cost / a.dof as f64;
        map.reduced_chi2 = Some(r);
        r.max(1.0)
    } else {
        1.0
    };
    for (i, r) in plan.reflectors.iter().enumerate() {
        let surveyed = r.sigma_m.is_some();
        let stations = count(i);
        let at = seen.binary_search(&i).ok();
        let position = at.map(|k| a.centers[k]);
        let covariance = at.map(|k| a.covariances[k] * scale);
        let weakest = covariance.map(|c| {
            let e = c.symmetric_eigen();
            let m = if e.eigenvalues[0] >= e.eigenvalues[1] {
                0
            } else {
                1
            };
            let v = e.eigenvectors.column(m);
            (e.eigenvalues[m].max(0.0).sqrt(), [v[0], v[1]])
        });
        let status = match weakest {
            _ if surveyed => MapStatus::Surveyed,
            None => MapStatus::NotSeen,
            Some(_) if stations < params.min_stations => MapStatus::TooFewStations,
            Some((s, d)) if s > params.unfixed_share * priors[i].sigma_m => {
                MapStatus::DirectionNotFixed {
                    sigma_m: s,
                    direction: d,
                }
            }
            Some(_) => MapStatus::Mapped,
        };
        map.reflectors.push(MappedReflector {
            id: r.id.clone(),
            drawn: drawn_of(i),
            prior: priors[i].center,
            prior_sigma_m: priors[i].sigma_m,
            position,
            covariance,
            sigma_m: if surveyed {
                r.sigma_m
            } else {
                weakest.map(|w| w.0)
            },
            stations,
            status,
        });
    }
    for (s, u) in uses.iter_mut().enumerate() {
        u.reflectors = (inputs[s].sightings.iter())
            .map(|o| plan.reflectors[o.reflector].id.clone())
            .collect();
        u.pose = active
            .iter()
            .position(|&x| x == s)
            .map(|k| crate::geom::PoseXYT::from(&project.lidar.robot_pose(&a.poses[k])));
    }
    map.stations = uses;
    map
}
