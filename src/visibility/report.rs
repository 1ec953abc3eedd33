//! The report of `plansight predict`: one [`TaskPrediction`] per task, as JSON
//! (`{"tasks": [...]}`) or as a readable table.
//!
//! # Units
//! Metres and radians, drawing frame; bearings in the robot frame.

use super::predict::{Blocker, Interval, Prediction, ReflectorState, WorkingCondition};
use crate::geom::{Pose, PoseXYT};
use serde::Serialize;

/// The predictions of a whole task sequence.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PredictionReport {
    /// One entry per task, in sequence order.
    pub tasks: Vec<TaskPrediction>,
}

/// The prediction at one task's pose.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskPrediction {
    /// Task id.
    pub task: String,
    /// Station id; `None` when the task gives a pose directly.
    pub station: Option<String>,
    /// Pose predicted for: metres, radians, drawing frame.
    pub pose: PoseXYT,
    /// Working condition 0–3 (paper §4; 0 = cannot be localized).
    pub condition: WorkingCondition,
    /// Reflectors in state `visible`.
    pub reflectors_visible: usize,
    /// Walls with enough hits to count as visible.
    pub walls_visible: usize,
    /// Beams that return from anything.
    pub total_hits: usize,
    /// Beams in the scan.
    pub beams: usize,
    /// Every reflector of the drawing, hidden ones too.
    pub reflectors: Vec<ReflectorReport>,
    /// Every standing wall.
    pub walls: Vec<SurfaceReport>,
    /// Every fixed structure.
    pub fixed: Vec<SurfaceReport>,
}

/// One reflector in the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReflectorReport {
    /// Reflector id.
    pub id: String,
    /// `visible`, `occluded`, `out_of_range` or `outside_fov`.
    pub state: String,
    /// Beams that return from it first.
    pub hits: usize,
    /// Beams pointing at its disc.
    pub beams_toward: usize,
    /// Distance to its centre, metres.
    pub range: f64,
    /// Bearing of its centre in the robot frame, radians.
    pub bearing: f64,
    /// What blocks it (`null` unless occluded, and when occluded by nothing:
    /// too few beams reach it).
    pub occluded_by: Option<Blocker>,
}

/// One wall or fixed structure in the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SurfaceReport {
    /// Id (DXF handle).
    pub id: String,
    /// Beams that return from it first.
    pub hits: usize,
    /// Visible part of the outline, in [0, 1].
    pub visible_fraction: f64,
    /// Outline length, metres.
    pub length: f64,
    /// Visible stretches along the outline.
    pub intervals: Vec<Interval>,
}

impl TaskPrediction {
    /// Builds the entry of one task from its prediction.
    pub fn new(task_id: &str, station: Option<&str>, pose: &Pose, p: &Prediction) -> Self {
        let surfaces = |v: &[super::predict::SurfaceVisibility]| {
            v.iter()
                .map(|s| SurfaceReport {
                    id: s.id.clone(),
                    hits: s.hits,
                    visible_fraction: s.visible_fraction,
                    length: s.length,
                    intervals: s.intervals.clone(),
                })
                .collect()
        };
        TaskPrediction {
            task: task_id.to_string(),
            station: station.map(str::to_string),
            pose: PoseXYT::from(pose),
            condition: p.condition,
            reflectors_visible: p.reflectors_visible,
            walls_visible: p.walls_visible,
            total_hits: p.returns,
            beams: p.beams,
            reflectors: p
                .reflectors
                .iter()
                .map(|r| ReflectorReport {
                    id: r.id.clone(),
                    state: r.state.name().to_string(),
                    hits: r.hits,
                    beams_toward: r.beams_toward,
                    range: r.range,
                    bearing: r.bearing,
                    occluded_by: match &r.state {
                        ReflectorState::Occluded { by } => by.clone(),
                        _ => None,
                    },
                })
                .collect(),
            walls: surfaces(&p.walls),
            fixed: surfaces(&p.fixed),
        }
    }

    /// Hidden reflectors as `id(reason)`: the blocker's id, `few` (too few
    /// beams, nothing in front), `range` or `fov`.
    fn hidden(&self) -> String {
        let v: Vec<String> = self
            .reflectors
            .iter()
            .filter(|r| r.state != "visible")
            .map(|r| {
                let why = match (r.state.as_str(), &r.occluded_by) {
                    ("occluded", Some(b)) => b.id.as_str(),
                    ("occluded", None) => "few",
                    ("out_of_range", _) => "range",
                    _ => "fov",
                };
                format!("{}({why})", r.id)
            })
            .collect();
        dash_if_empty(v.join(","))
    }

    fn visible(&self) -> String {
        let v: Vec<&str> = self
            .reflectors
            .iter()
            .filter(|r| r.state == "visible")
            .map(|r| r.id.as_str())
            .collect();
        dash_if_empty(v.join(","))
    }
}

fn dash_if_empty(s: String) -> String {
    if s.is_empty() { "-".into() } else { s }
}

impl PredictionReport {
    /// A readable table: one row per task (condition, visible and hidden
    /// reflectors, visible walls, total hits), then a loud line for every
    /// task that cannot be localized.
    pub fn render_table(&self) -> String {
        let mut table = PredictionTable::default();
        self.tasks.iter().for_each(|t| table.push(t));
        table.render()
    }
}

/// The table of [`PredictionReport::render_table`], built one task at a
/// time: a long sequence need not keep every task's surfaces to print it
/// (10,000 tasks over 2,000 walls hold about 1 GB of them).
#[derive(Clone, Debug, Default)]
pub struct PredictionTable {
    rows: Vec<[String; 7]>,
    lost: Vec<String>,
}

impl PredictionTable {
    /// Adds `t`'s row.
    pub fn push(&mut self, t: &TaskPrediction) {
        let walls = format!("{}/{}", t.walls_visible, t.walls.len());
        self.push_row(
            t.task.clone(),
            t.station.as_deref(),
            t.condition,
            t.visible(),
            t.hidden(),
            walls,
            t.total_hits,
        );
    }

    /// Adds the row of task `task_id` at `station` from its prediction: the
    /// row [`push`](Self::push) adds for `TaskPrediction::new(.., p)`.
    pub fn push_prediction(&mut self, task_id: &str, station: Option<&str>, p: &Prediction) {
        let visible: Vec<&str> = (p.reflectors.iter())
            .filter(|r| r.state == ReflectorState::Visible)
            .map(|r| r.id.as_str())
            .collect();
        let hidden: Vec<String> = (p.reflectors.iter())
            .filter_map(|r| {
                let why = match &r.state {
                    ReflectorState::Visible => return None,
                    ReflectorState::Occluded { by: Some(b) } => b.id.as_str(),
                    ReflectorState::Occluded { by: None } => "few",
                    ReflectorState::OutOfRange => "range",
                    ReflectorState::OutsideFov => "fov",
                };
                Some(format!("{}({why})", r.id))
            })
            .collect();
        let walls = format!("{}/{}", p.walls_visible, p.walls.len());
        let (visible, hidden) = (
            dash_if_empty(visible.join(",")),
            dash_if_empty(hidden.join(",")),
        );
        self.push_row(
            task_id.to_string(),
            station,
            p.condition,
            visible,
            hidden,
            walls,
            p.returns,
        );
    }

    #[allow(clippy::too_many_arguments)]
    fn push_row(
        &mut self,
        task: String,
        station: Option<&str>,
        condition: WorkingCondition,
        visible: String,
        hidden: String,
        walls: String,
        hits: usize,
    ) {
        let unlocalizable = condition == WorkingCondition::Unlocalizable;
        self.rows.push([
            task.clone(),
            station.unwrap_or("-").to_string(),
            format!(
                "{}{}",
                condition.label(),
                if unlocalizable { " !!" } else { "" }
            ),
            visible,
            hidden,
            walls,
            hits.to_string(),
        ]);
        if unlocalizable {
            self.lost.push(task);
        }
    }

    /// Tasks that cannot be localized (condition 0), so far.
    pub fn unlocalizable(&self) -> usize {
        self.lost.len()
    }

    /// The table, columns aligned over every row.
    pub fn render(&self) -> String {
        let header = [
            "task",
            "station",
            "condition",
            "reflectors visible",
            "reflectors hidden (why)",
            "walls visible",
            "hits",
        ];
        let mut width: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
        for r in &self.rows {
            for (w, c) in width.iter_mut().zip(r) {
                *w = (*w).max(c.chars().count());
            }
        }
        let line = |cells: Vec<&str>| {
            let s: Vec<String> = cells
                .iter()
                .zip(&width)
                .map(|(c, w)| format!("{c:<w$}"))
                .collect();
            s.join("  ").trim_end().to_string() + "\n"
        };
        let mut out = line(header.to_vec());
        for r in &self.rows {
            out += &line(r.iter().map(String::as_str).collect());
        }
        if !self.lost.is_empty() {
            out += &format!(
                "!! UNLOCALIZABLE at {} task(s): {} (no visible reflector and no visible built wall)\n",
                self.lost.len(),
                self.lost.join(", ")
            );
        }
        out
    }
}
