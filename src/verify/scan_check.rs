//! The scan against the drawing at the final estimate, beam by beam: what the
//! drawing predicts and the scan does not show (a wall not built yet, a
//! reflector missing, many empty beams), and what the scan shows that the
//! drawing does not (an unplanned obstacle). Localization is robust to these
//! faults; this check makes them visible in the station record.

use crate::geom::{Point, Pose, Vec2};
use crate::lidar::{LidarModel, Scan};
use crate::localize::Excluded;
use crate::sequence::Scene;
use crate::visibility::{SceneCaster, Target};
use std::collections::BTreeMap;

/// A return within this distance of the predicted surface is explained by it,
/// metres (at least 10 σ of the range noise).
const EXPLAINED_M: f64 = 0.15;
/// A wall is "not seen" when it should take this many beams or more ...
const MIN_WALL_BEAMS: usize = 20;
/// ... and this fraction of them pass through it or return nothing.
const WALL_MISSING_FRACTION: f64 = 0.8;
/// A reflector is "not seen" when this many beams or more should hit it and
/// none returns bright near it (fewer: too near the edge of detectability).
const MIN_REFLECTOR_BEAMS: usize = 5;
/// Empty beams where a surface is predicted, above this fraction, are noted.
const DROPOUT_NOTE_FRACTION: f64 = 0.2;
/// An unexplained cluster is noted from this many beams and this size, metres
/// (smaller ones are people's legs, cables, ghosts already reported).
const MIN_CLUSTER_BEAMS: usize = 10;
const MIN_CLUSTER_SIZE_M: f64 = 0.2;
/// Consecutive unexplained points further apart than this start a new cluster, metres.
const CLUSTER_GAP_M: f64 = 0.3;
/// At most this many clusters are described.
const MAX_CLUSTER_NOTES: usize = 3;
/// Below this fraction of returns landing on the drawn surfaces the estimate
/// is refused: at a wrong pose (a kidnapped robot, another station's scan)
/// most returns land nowhere near the drawing; at the right one, even with a
/// wall not built and a pallet in view, well over half do.
const MIN_EXPLAINED_FRACTION: f64 = 0.5;
/// Below this fraction of all returns landing on the drawn surfaces, with over
/// [`MAX_SHORT_FRACTION`] of them stopped short, the estimate stands but cannot
/// verify the placement (DEGRADED): too much of the view is blocked. (Fault-free
/// simulated stations land ≥ 99.9 %, stations with a wall not built, a pallet
/// in view or 30 % dropouts ≥ 98 %; the mirror-image room of the demo floor,
/// matched at the wrong room, 79 %, which [`GOOD_LANDED_FRACTION`] catches.)
const GOOD_EXPLAINED_FRACTION: f64 = 0.9;
/// ... judged from this many returns where the drawing has a surface.
const MIN_RETURNS_FOR_FIT: usize = 50;
/// Returns in front of a drawn surface may be unplanned objects in the way (a
/// site is cluttered: pallets, stacks, a hoarding); returns beyond one went
/// through where the drawing has a standing surface, which no clutter does.
/// Among the returns that land on a drawn surface or beyond it (beyond walls
/// found not built excepted), fault-free and cluttered stations land on it
/// ≥ 99 %; another station's scan in the demo floor's look-alike room 94 %.
/// Below this fraction the estimate is DEGRADED even if clutter explains
/// the rest ...
const GOOD_LANDED_FRACTION: f64 = 0.97;
/// ... and refused (with the all-returns fraction under its limit) below this.
const MIN_LANDED_FRACTION: f64 = 0.9;
/// More than this fraction of the returns stopped short: too little of the
/// drawing is seen to vouch for the estimate (DEGRADED).
const MAX_SHORT_FRACTION: f64 = 0.5;

/// What [`check_scan`] found.
#[derive(Debug, Default)]
pub struct ScanCheck {
    /// Standing walls of the drawing that the scan looks through.
    pub walls_not_seen: Vec<Excluded>,
    /// Reflectors that should be in view but return nothing bright.
    pub reflectors_not_seen: Vec<Excluded>,
    /// Observations that do not change the verdict (dropouts, obstacles).
    pub notes: Vec<String>,
    /// Returns of beams toward a drawn surface ...
    pub returned: usize,
    /// ... those that land on it ...
    pub explained: usize,
    /// ... those in front of it (something in the way) ...
    pub short: usize,
    /// ... and those beyond it, not counting walls found not built.
    pub beyond: usize,
}

impl ScanCheck {
    fn explained_fraction(&self) -> f64 {
        self.explained as f64 / self.returned.max(1) as f64
    }

    /// Of the returns on or beyond the drawn surfaces, those on them.
    fn landed_fraction(&self) -> f64 {
        self.explained as f64 / (self.explained + self.beyond).max(1) as f64
    }

    fn short_fraction(&self) -> f64 {
        self.short as f64 / self.returned.max(1) as f64
    }

    /// Why the scan fits the drawing at the estimate only in part (a
    /// concern: DEGRADED), if it does; `None` also when [`Self::misfit`] applies.
    pub fn poor_fit(&self) -> Option<String> {
        if self.returned < MIN_RETURNS_FOR_FIT || self.misfit().is_some() {
            return None;
        }
        let (f, landed) = (self.explained_fraction(), self.landed_fraction());
        let short = self.short_fraction();
        // Clutter in front of the walls alone does not degrade: beyond-returns do.
        let poor = landed < GOOD_LANDED_FRACTION
            || (f < GOOD_EXPLAINED_FRACTION && short > MAX_SHORT_FRACTION);
        poor.then(|| {
            format!(
                "the scan fits the drawing only in part at the estimate: {:.0} % of the {} returns toward drawn surfaces land on them, {:.0} % stop short (something in the way) and {:.0} % go beyond (a look-alike place, another station's scan, or much unplanned clutter?)",
                100.0 * f,
                self.returned,
                100.0 * short,
                100.0 * self.beyond as f64 / self.returned.max(1) as f64
            )
        })
    }

    /// Why the estimate cannot be where the scan was taken, if it cannot.
    pub fn misfit(&self) -> Option<String> {
        let f = self.explained_fraction();
        (self.returned >= MIN_RETURNS_FOR_FIT
            && f < MIN_EXPLAINED_FRACTION
            && self.landed_fraction() < MIN_LANDED_FRACTION)
            .then(|| {
            format!(
                "the scan does not fit the drawing at the estimate: only {:.0} % of the {} returns toward drawn surfaces land on them (wrong place, a kidnapped robot, or another station's scan?)",
                100.0 * f,
                self.returned
            )
        })
    }
}

#[derive(Default)]
struct Count {
    predicted: usize,
    missing: usize,
}

/// Compares `scan`, taken at `pose` (the lidar's: `[lidar] mount` is the
/// caller's to apply), with the scene it should show (the
/// drawing's, with every standing wall). Beams toward the walls in `skip`
/// (already reported off-plan) are not judged: their faults are named.
pub fn check_scan(
    scene: &Scene,
    scan: &Scan,
    pose: &Pose,
    lidar: &LidarModel,
    skip: &[String],
) -> ScanCheck {
    check_scan_with(&SceneCaster::new(scene), scene, scan, pose, lidar, skip)
}

/// [`check_scan`] with `caster`, the ray caster of `scene`, built by the
/// caller once for many scans.
pub fn check_scan_with(
    caster: &SceneCaster,
    scene: &Scene,
    scan: &Scan,
    pose: &Pose,
    lidar: &LidarModel,
    skip: &[String],
) -> ScanCheck {
    let gate = EXPLAINED_M.max(10.0 * lidar.range_sigma_m);
    let origin = Point::from(pose.translation.vector);
    let heading = pose.rotation.angle();
    let mut t = Tally::default();
    let hits = caster.cast_fan(
        &origin,
        scan.angles.iter().map(|a| heading + a),
        lidar.max_range_m,
    );
    for (i, hit) in hits.into_iter().enumerate() {
        let r = scan.ranges[i];
        let hit = hit.filter(|h| h.range >= lidar.min_range_m);
        let world = || pose * scan.point(i).unwrap_or(Point::origin());
        let Some(h) = hit else {
            if r.is_finite() {
                t.unexplained.push((i, world()));
            }
            continue;
        };
        if let Target::Wall(w) = h.target
            && skip.contains(&scene.walls[w].id)
        {
            continue;
        }
        if r.is_finite() && r < h.range - gate {
            t.unexplained.push((i, world()));
        }
        let bright =
            !scan.intensities[i].is_finite() || scan.intensities[i] >= lidar.intensity_threshold;
        t.beam(i, r, h.range, h.target, gate, bright);
    }
    t.into_check(scene, scan.len())
}

/// Beam by beam, what the drawing predicts against what the scan shows.
#[derive(Default)]
struct Tally {
    walls: BTreeMap<usize, Count>,
    reflectors: BTreeMap<usize, Count>,
    /// Per empty beam toward a surface: the wall it was toward, if a wall.
    empty: Vec<(usize, Option<usize>)>,
    /// Beams toward a judged surface.
    predicted: usize,
    /// Returns the drawing does not explain (beam, world point): nothing
    /// predicted there, or short of the surface.
    unexplained: Vec<(usize, Point)>,
    returned: usize,
    explained: usize,
    short: usize,
    /// Returns beyond the drawn surface, with the wall they went through.
    beyond_returns: Vec<Option<usize>>,
}

impl Tally {
    /// Counts beam `i` with range `r` toward `target`, predicted at `range`.
    fn beam(&mut self, i: usize, r: f64, range: f64, target: Target, gate: f64, bright: bool) {
        self.predicted += 1;
        let seen = r.is_finite() && (r - range).abs() <= gate;
        self.returned += usize::from(r.is_finite());
        self.explained += usize::from(seen);
        let beyond = !r.is_finite() || r > range + gate;
        self.short += usize::from(r.is_finite() && r < range - gate);
        if r.is_finite() && r > range + gate {
            self.beyond_returns.push(match target {
                Target::Wall(w) => Some(w),
                _ => None,
            });
        }
        let empty_toward = match target {
            Target::Wall(w) => {
                let c = self.walls.entry(w).or_default();
                c.predicted += 1;
                c.missing += usize::from(beyond);
                Some(w)
            }
            Target::Reflector(k) => {
                let c = self.reflectors.entry(k).or_default();
                c.predicted += 1;
                c.missing += usize::from(!(seen && bright));
                None
            }
            Target::Fixed(_) => None,
        };
        if !r.is_finite() {
            self.empty.push((i, empty_toward));
        }
    }

    /// The walls and reflectors not seen, the fractions and the notes.
    fn into_check(self, scene: &Scene, beams: usize) -> ScanCheck {
        let mut out = ScanCheck {
            returned: self.returned,
            explained: self.explained,
            short: self.short,
            ..Default::default()
        };
        let mut gone: Vec<usize> = Vec::new();
        for (&w, c) in &self.walls {
            if c.predicted >= MIN_WALL_BEAMS
                && c.missing as f64 >= WALL_MISSING_FRACTION * c.predicted as f64
            {
                gone.push(w);
                out.walls_not_seen.push(Excluded {
                    id: scene.walls[w].id.clone(),
                    reason: format!(
                        "not seen where the drawing has it: {} of the {} beams toward it pass through or return nothing (not built yet?)",
                        c.missing, c.predicted
                    ),
                });
            }
        }
        for (&k, c) in &self.reflectors {
            if c.predicted >= MIN_REFLECTOR_BEAMS && c.missing == c.predicted {
                out.reflectors_not_seen.push(Excluded {
                    id: scene.reflectors[k].id.clone(),
                    reason: format!(
                        "not seen: none of the {} beams toward it returns bright (missing, covered or dirty?)",
                        c.predicted
                    ),
                });
            }
        }
        // Empty beams, not counting those through a wall that is not there.
        let standing = |w: &Option<usize>| w.is_none_or(|w| !gone.contains(&w));
        out.beyond = self.beyond_returns.iter().filter(|w| standing(w)).count();
        let through_gone: usize = gone.iter().map(|w| self.walls[w].predicted).sum();
        let n_empty = self.empty.iter().filter(|(_, w)| standing(w)).count();
        let expected = self.predicted.saturating_sub(through_gone);
        if expected > 0 && n_empty as f64 > DROPOUT_NOTE_FRACTION * expected as f64 {
            out.notes.push(format!(
                "{:.0} % of the {expected} beams that the drawing expects a return from came back empty (dropouts: dust, rain, a dark or glossy surface?)",
                100.0 * n_empty as f64 / expected as f64
            ));
        }
        out.notes.extend(cluster_notes(&self.unexplained, beams));
        out
    }
}

/// Groups unexplained returns (beam index, world point) into clusters of
/// neighbouring beams and describes the large ones.
fn cluster_notes(points: &[(usize, Point)], beams: usize) -> Vec<String> {
    let mut clusters: Vec<Vec<Point>> = Vec::new();
    let mut last: Option<(usize, Point)> = None;
    for &(i, p) in points {
        let joins = last.is_some_and(|(j, q)| i - j <= 3 && (p - q).norm() <= CLUSTER_GAP_M);
        match clusters.last_mut() {
            Some(c) if joins => c.push(p),
            _ => clusters.push(vec![p]),
        }
        last = Some((i, p));
    }
    // A cluster across the 360° seam is one.
    if clusters.len() > 1
        && let (Some(&(i0, p0)), Some(&(i1, p1))) = (points.first(), points.last())
        && i0 + beams - i1 <= 3
        && (p0 - p1).norm() <= CLUSTER_GAP_M
    {
        let first = clusters.remove(0);
        clusters.last_mut().expect("two or more").extend(first);
    }
    let mut big: Vec<(usize, Point, f64)> = clusters
        .iter()
        .filter(|c| c.len() >= MIN_CLUSTER_BEAMS)
        .filter_map(|c| {
            let n = c.len() as f64;
            let centre = Point::from(c.iter().fold(Vec2::zeros(), |s, p| s + p.coords) / n);
            let mut b = crate::geom::Aabb::empty();
            c.iter().for_each(|p| b.extend(p));
            let size = b.size().norm();
            (size >= MIN_CLUSTER_SIZE_M).then_some((c.len(), centre, size))
        })
        .collect();
    big.sort_by_key(|b| std::cmp::Reverse(b.0));
    let mut notes: Vec<String> = big
        .iter()
        .take(MAX_CLUSTER_NOTES)
        .map(|(n, c, size)| {
            format!(
                "{n} beams hit something the drawing does not have around ({:.2}, {:.2}), {size:.2} m across (an unplanned obstacle: a pallet, a machine?)",
                c.x, c.y
            )
        })
        .collect();
    if big.len() > MAX_CLUSTER_NOTES {
        notes.push(format!(
            "and {} more such unplanned objects",
            big.len() - MAX_CLUSTER_NOTES
        ));
    }
    notes
}
