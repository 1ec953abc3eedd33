//! `plan`: a 1:1 DXF site drawing → [`SitePlan`], the site model every later stage reads.
//!
//! # Units
//! DXF coordinates are in the drawing's units (`$INSUNITS`, or the task file's
//! override); everything in a [`SitePlan`] is metres and radians.
//!
//! # Roles
//! Each modelspace entity gets a role from its layer name ([`LayerRoles`]):
//! walls (built during the sequence), reflectors (retro-reflective columns),
//! stations (planned robot poses) and fixed structures (always present).
//! Entities on other layers are counted but not used.

mod error;
mod frame;
mod layers;
mod read;
mod survey;
mod units;
mod write;

pub use error::PlanError;
pub use frame::WallFrame;
pub use layers::{LayerRoles, Role, normalise_layer_name};
pub(crate) use read::catch_reader_panic;
pub use read::{ImportOptions, InspectIds, InspectReport, inspect};
pub use survey::{
    DEFAULT_SURVEY_SIGMA_MM, SURVEY_LAYER, SURVEY_OFFSET_WARN_M, SurveyError, SurveyErrorKind,
    SurveyRow, SurveyedReflector, apply_survey, load_survey, survey_table, survey_text,
};
pub use units::Units;
pub use write::{PlanWriter, WriteEntity};

use crate::geom::{Aabb, Point, Segment};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The outline of a wall or fixed structure, in metres.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Geometry {
    /// A chain of points; `closed` joins the last back to the first (a wall
    /// outline polygon). Open chains are thin faces. Arcs are already tessellated.
    Polyline {
        /// Vertices in metres, drawing frame.
        points: Vec<Point>,
        /// True for a closed outline.
        closed: bool,
    },
    /// A circle (a round column).
    Circle {
        /// Centre in metres.
        center: Point,
        /// Radius in metres.
        radius: f64,
    },
}

impl Geometry {
    /// The straight segments of a polyline (closing segment included); empty for a circle.
    pub fn segments(&self) -> Vec<Segment> {
        match self {
            Geometry::Polyline { points, closed } => {
                let mut s: Vec<Segment> = points
                    .windows(2)
                    .map(|w| Segment::new(w[0], w[1]))
                    .collect();
                if *closed && points.len() > 2 {
                    s.push(Segment::new(points[points.len() - 1], points[0]));
                }
                s
            }
            Geometry::Circle { .. } => Vec::new(),
        }
    }

    /// Bounding box.
    pub fn aabb(&self) -> Aabb {
        let mut b = Aabb::empty();
        match self {
            Geometry::Polyline { points, .. } => points.iter().for_each(|p| b.extend(p)),
            Geometry::Circle { center, radius } => {
                b.extend(&Point::new(center.x - radius, center.y - radius));
                b.extend(&Point::new(center.x + radius, center.y + radius));
            }
        }
        b
    }

    /// Length of the outline in metres (perimeter for closed shapes).
    pub fn length(&self) -> f64 {
        match self {
            // As the sum over `segments()`, in that order, without the Vec.
            Geometry::Polyline { points, closed } => {
                let open: f64 = (points.windows(2))
                    .map(|w| Segment::new(w[0], w[1]).length())
                    .sum();
                match (*closed && points.len() > 2, points.first(), points.last()) {
                    (true, Some(&first), Some(&last)) => open + Segment::new(last, first).length(),
                    _ => open,
                }
            }
            Geometry::Circle { radius, .. } => std::f64::consts::TAU * radius,
        }
    }
}

/// Where an item came from in the drawing: layer and entity handle.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Source {
    /// Layer name as written in the file.
    pub layer: String,
    /// DXF entity handle (hex, upper case). For entities expanded from a block
    /// INSERT: `<insert handle>/<entity handle in the block>`.
    pub handle: String,
}

/// A wall that is built during the sequence.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Wall {
    /// Unique id: the DXF handle (see [`Source::handle`]).
    pub id: String,
    /// Layer and handle.
    pub source: Source,
    /// Outline in metres.
    pub geometry: Geometry,
}

/// A retro-reflective column used as an artificial landmark.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reflector {
    /// Id: the `ID`/`NAME` attribute of its block INSERT, else the handle.
    pub id: String,
    /// Layer and handle.
    pub source: Source,
    /// Centre in metres.
    pub center: Point,
    /// Diameter in metres.
    pub diameter: f64,
    /// σ of `center` (isotropic, metres) when it was surveyed or mapped
    /// (`[plan] survey`); `None` for a drawn position, which the reflector
    /// fix takes as exact to its own default (`LocalizeParams::map_sigma_m`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma_m: Option<f64>,
}

/// A planned robot station.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Station {
    /// Id: the `ID`/`NAME` attribute of its INSERT, else the handle.
    pub id: String,
    /// Layer and handle.
    pub source: Source,
    /// Planned position in metres.
    pub position: Point,
    /// Planned heading in radians (INSERT rotation); `None` for a POINT station,
    /// whose heading must come from the task file.
    pub heading: Option<f64>,
}

/// A structure that stands for the whole sequence (column, fence, existing wall).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fixed {
    /// Unique id: the DXF handle.
    pub id: String,
    /// Layer and handle.
    pub source: Source,
    /// Outline in metres.
    pub geometry: Geometry,
}

/// One layer of the drawing as used in modelspace.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LayerInfo {
    /// Layer name as written in the file.
    pub name: String,
    /// Modelspace entities on it (INSERT counted once).
    pub entities: usize,
    /// The role its name maps to, if any.
    pub role: Option<Role>,
}

/// The site model: what the drawing says, in metres.
#[derive(Clone, Debug, Serialize)]
pub struct SitePlan {
    /// The DXF file it was read from.
    pub path: PathBuf,
    /// `$ACADVER` as a name such as `R2018` (`unknown` when the header has none).
    pub version: String,
    /// The units the coordinates were read in.
    pub units: Units,
    /// True when `units` came from the task file, not `$INSUNITS`.
    pub units_overridden: bool,
    /// Metres per drawing unit.
    pub scale_to_m: f64,
    /// Extents of all modelspace geometry that was read, in metres.
    pub extents: Aabb,
    /// Walls built during the sequence.
    pub walls: Vec<Wall>,
    /// Reflector columns.
    pub reflectors: Vec<Reflector>,
    /// Planned stations.
    pub stations: Vec<Station>,
    /// Fixed structures.
    pub fixed: Vec<Fixed>,
    /// Layers used in modelspace.
    pub layers: Vec<LayerInfo>,
    /// Modelspace entity counts by DXF type name (INSERT counted once).
    pub entity_counts: BTreeMap<String, usize>,
    /// Things the import skipped or could not use, one sentence each.
    pub warnings: Vec<String>,
    /// The surveyed reflectors applied (`[plan] survey`), in file order;
    /// empty for a drawing as drawn.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub survey: Vec<SurveyedReflector>,
}

impl SitePlan {
    /// Loads and converts a DXF drawing. Never panics on bad input.
    pub fn load(path: impl Into<PathBuf>, opts: &ImportOptions) -> Result<SitePlan, PlanError> {
        read::load(path.into(), opts)
    }

    /// Converts a DXF drawing held in memory, exactly as [`SitePlan::load`]
    /// would the file: `path` only names the drawing in errors and in
    /// [`SitePlan::path`]. Never panics on bad input.
    pub fn from_bytes(
        path: impl Into<PathBuf>,
        bytes: &[u8],
        opts: &ImportOptions,
    ) -> Result<SitePlan, PlanError> {
        read::from_bytes(path.into(), bytes, opts)
    }

    /// The wall with this id (handle).
    pub fn wall(&self, id: &str) -> Option<&Wall> {
        self.walls.iter().find(|w| w.id.eq_ignore_ascii_case(id))
    }

    /// The station with this id.
    pub fn station(&self, id: &str) -> Option<&Station> {
        self.stations.iter().find(|s| s.id == id)
    }

    /// A sentence when the extents are absurd for a site in the units the
    /// drawing was read in (see [`SITE_SIZE_RANGE_M`]); `None` for an empty
    /// drawing.
    pub fn extents_implausible(&self) -> Option<String> {
        if self.extents.is_empty() {
            return None;
        }
        let size = self.extents.size();
        let across = size.x.max(size.y);
        let (lo, hi) = SITE_SIZE_RANGE_M;
        if (lo..=hi).contains(&across) {
            return None;
        }
        Some(format!(
            "The drawing measures {:.3} × {:.3} m read as {}{}: {} for a site (under {lo} m or over {} km across); its units are probably wrong. Set [plan] units in the task file (`plansight inspect --units`).",
            size.x,
            size.y,
            self.units,
            if self.units_overridden {
                " (from the task file)"
            } else {
                " (from $INSUNITS)"
            },
            if across < lo {
                "too small"
            } else {
                "too large"
            },
            hi / 1000.0,
        ))
    }

    /// A sentence when the drawing's scale is implausible for a site, which
    /// almost always means wrong units (a millimetre drawing read as metres
    /// gives 100 m reflectors; metres read as millimetres, 0.1 mm ones).
    /// Reflector columns are the one item of known size on every drawing.
    pub fn units_implausible(&self) -> Option<String> {
        let (lo, hi) = REFLECTOR_DIAMETER_RANGE_M;
        let odd: Vec<&Reflector> = self
            .reflectors
            .iter()
            .filter(|r| !(lo..=hi).contains(&r.diameter))
            .collect();
        let r = odd.first()?;
        let size = self.extents.size();
        Some(format!(
            "{} of {} reflectors (e.g. {}, {:.4} m across) are not {} to {} m across, and the site measures {:.1} × {:.1} m: the drawing's units look wrong (read as {}{}); set [plan] units in the task file",
            odd.len(),
            self.reflectors.len(),
            r.id,
            r.diameter,
            lo,
            hi,
            size.x,
            size.y,
            self.units,
            if self.units_overridden {
                ", from the task file"
            } else {
                ", from $INSUNITS"
            }
        ))
    }
}

/// Sizes a site plausibly has, metres, across its larger side: a drawing
/// smaller than 1 m or larger than 10 km is almost always read in the wrong
/// units (inches read as millimetres give a 25 m house 0.98 m wide).
pub const SITE_SIZE_RANGE_M: (f64, f64) = (1.0, 10_000.0);

/// Diameters a reflector column plausibly has, metres: 10 mm film strips to
/// 1 m drums. Wrong units scale them by 25.4 (inches), 100 or 1000 and land
/// outside; a ×10 slip (mm read as cm) is caught only for reflectors over 100 mm.
pub const REFLECTOR_DIAMETER_RANGE_M: (f64, f64) = (0.01, 1.0);
