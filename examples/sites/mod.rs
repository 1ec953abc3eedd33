//! The shipped example sites as data, and their generation into `plans/*.dxf`
//! and `tasks/*.toml`. Included by `examples/make_examples.rs` and by
//! `tests/examples_files.rs` (kept out of the library: it is example content).
//!
//! # Units
//! Site data is in drawing millimetres (x right, y up, headings in radians,
//! counter-clockwise from +x); [`write_dxf`] converts to metres for
//! [`plansight::plan::PlanWriter`], which writes millimetres again.

mod demo;
mod hidden;
mod seed;
mod write_dxf;
mod write_toml;

use plansight::plan::PlanError;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use write_dxf::write_dxf;
pub use write_toml::task_file;

/// A closed outline on a layer; `tag` names it inside the site definition.
pub struct Outline {
    /// Layer name.
    pub layer: &'static str,
    /// Short name used by tasks and messages, e.g. `S-west`.
    pub tag: &'static str,
    /// Vertices in mm, counter-clockwise.
    pub points: Vec<[f64; 2]>,
}

/// A reflector column or a station: id, position (mm), heading (rad).
pub struct Marker {
    /// The `ID` attribute.
    pub id: &'static str,
    /// Position in mm.
    pub at: [f64; 2],
    /// Heading in radians (stations; 0 for reflectors).
    pub heading: f64,
}

/// A marker (reflector or station) at (x, y) mm with a heading in radians.
pub fn marker(id: &'static str, x: f64, y: f64, heading: f64) -> Marker {
    Marker {
        id,
        at: [x, y],
        heading,
    }
}

/// An annotation item (no role): a line or a closed outline, in mm.
pub enum Note {
    /// A LINE.
    Line(&'static str, [f64; 2], [f64; 2]),
    /// A closed LWPOLYLINE.
    Outline(&'static str, Vec<[f64; 2]>),
}

/// Where the robot localizes for a task.
pub enum At {
    /// A station of the drawing, by id.
    Station(&'static str),
    /// A pose in mm and degrees (not in the drawing).
    Pose([f64; 2], f64),
}

/// What a task builds: every wall on a layer, or one wall (written as its handle).
pub enum Build {
    /// All walls on this layer.
    Layer(&'static str),
    /// The wall with this tag.
    Wall(&'static str),
}

/// One task of the sequence: localize at `at`, then build `build`.
pub struct Task {
    /// Task id.
    pub id: &'static str,
    /// Where the robot localizes.
    pub at: At,
    /// Built after localizing.
    pub build: Vec<Build>,
    /// One line for the task file.
    pub note: &'static str,
}

/// A whole example site.
pub struct Site {
    /// File stem: `plans/<name>.dxf`, `tasks/<name>.toml`.
    pub name: &'static str,
    /// Header comment lines of the task file.
    pub about: &'static [&'static str],
    /// Layers with AutoCAD colour index, declared in this order.
    pub layers: Vec<(&'static str, u8)>,
    /// Walls built during the sequence.
    pub walls: Vec<Outline>,
    /// Fixed structures (columns, existing building).
    pub fixed: Vec<Outline>,
    /// Reflector diameter in mm.
    pub reflector_diameter: f64,
    /// Reflectors.
    pub reflectors: Vec<Marker>,
    /// Stations.
    pub stations: Vec<Marker>,
    /// Length of the station arrow glyph, mm (also sets attribute text height).
    pub glyph_mm: f64,
    /// Annotation geometry.
    pub notes: Vec<Note>,
    /// The build sequence.
    pub tasks: Vec<Task>,
    /// `[lidar]` lines: key, TOML value, comment.
    pub lidar: Vec<(&'static str, String, &'static str)>,
    /// `[tolerance]`: position mm, heading degrees.
    pub tolerance: (f64, f64),
    /// `[tolerance] wall_mm` and its comment, when written.
    pub wall_mm: Option<(f64, &'static str)>,
    /// Write an explicit `[layers]` table (else the defaults are described).
    pub explicit_layers: bool,
}

// The sequence queries are used by tests/examples_files.rs, not by make_examples.
#[allow(dead_code)]
impl Site {
    /// Indices into `walls` that task `k` builds, in wall order.
    pub fn built_by(&self, k: usize) -> Vec<usize> {
        let mut out: Vec<usize> = Vec::new();
        for b in &self.tasks[k].build {
            for (i, w) in self.walls.iter().enumerate() {
                let hit = match b {
                    Build::Layer(l) => w.layer == *l,
                    Build::Wall(t) => w.tag == *t,
                };
                if hit && !out.contains(&i) {
                    out.push(i);
                }
            }
        }
        out
    }

    /// Indices of the walls standing while the robot localizes at task `k`:
    /// those built by tasks `0..k`.
    pub fn standing_at(&self, k: usize) -> Vec<usize> {
        (0..k).flat_map(|j| self.built_by(j)).collect()
    }

    /// The position (mm) where task `k` localizes.
    pub fn task_position(&self, k: usize) -> [f64; 2] {
        match &self.tasks[k].at {
            At::Pose(p, _) => *p,
            At::Station(id) => {
                self.stations
                    .iter()
                    .find(|s| s.id == *id)
                    .unwrap_or_else(|| panic!("site {}: no station `{id}`", self.name))
                    .at
            }
        }
    }
}

/// Every example site: the seed site, the demo floor and the hidden corner.
pub fn all() -> Vec<Site> {
    vec![seed::site(), demo::site(), hidden::site()]
}

/// Writes `plans/<name>.dxf` and `tasks/<name>.toml` for every site under
/// `root` (creating the folders); returns the files written.
pub fn generate(root: &Path) -> Result<Vec<PathBuf>, PlanError> {
    let mut written = Vec::new();
    for site in all() {
        let plans = root.join("plans");
        let tasks = root.join("tasks");
        for dir in [&plans, &tasks] {
            std::fs::create_dir_all(dir).map_err(|e| PlanError::Write {
                path: dir.to_path_buf(),
                message: e.to_string(),
            })?;
        }
        let dxf = plans.join(format!("{}.dxf", site.name));
        let handles: BTreeMap<&str, String> = write_dxf(&site, &dxf)?;
        let toml = tasks.join(format!("{}.toml", site.name));
        std::fs::write(&toml, task_file(&site, &handles)).map_err(|e| PlanError::Write {
            path: toml.clone(),
            message: e.to_string(),
        })?;
        written.push(dxf);
        written.push(toml);
    }
    Ok(written)
}

/// An axis-aligned rectangle `x0..x1 × y0..y1` (mm), counter-clockwise.
pub fn rect(x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<[f64; 2]> {
    vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
}
