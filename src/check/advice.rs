//! What `advise` returns: the ranked positions and the verdicts before and
//! after, with the text `plansight advise` prints.
//!
//! # Units
//! Positions in metres, drawing frame.

use super::accuracy::Verdict;
use crate::geom::Point;
use crate::plan::{Reflector, Source};
use serde::Serialize;
use std::fmt::Write;

/// A station's verdict before or after the advice.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskVerdict {
    /// Task id.
    pub task: String,
    /// Its verdict.
    pub verdict: Verdict,
    /// 3σ over the tolerance; `null` when a direction is free.
    pub tolerance_use: Option<f64>,
}

/// One advised reflector position.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AdvisedPosition {
    /// Id for the drawing: `ADV1`, `ADV2`, … (skipping ids already used).
    pub id: String,
    /// Centre x, metres, drawing frame.
    pub x: f64,
    /// Centre y, metres, drawing frame.
    pub y: f64,
    /// Stations it turns from not OK to OK (given the positions before it).
    pub rescues: Vec<String>,
    /// Stations it is predicted visible from.
    pub seen_from: Vec<String>,
    /// Worst station's tolerance use once it is added; `null` while a station stays free.
    pub worst_tolerance_use: Option<f64>,
}

/// The advice: ranked positions, best first.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Advice {
    /// Diameter of the advised reflectors (the drawing's), metres.
    pub diameter_m: f64,
    /// Grid spacing used, metres.
    pub spacing_m: f64,
    /// Candidate positions considered.
    pub candidates: usize,
    /// Verdicts without new reflectors.
    pub before: Vec<TaskVerdict>,
    /// The positions, in the order chosen (best first).
    pub positions: Vec<AdvisedPosition>,
    /// Verdicts with every advised reflector.
    pub after: Vec<TaskVerdict>,
    /// True when every station is OK afterwards.
    pub all_ok: bool,
}

impl Advice {
    /// The advised reflectors as drawing items on `layer` (to re-check a
    /// project with them in memory).
    pub fn reflectors(&self, layer: &str) -> Vec<Reflector> {
        self.positions
            .iter()
            .map(|p| Reflector {
                id: p.id.clone(),
                source: Source {
                    layer: layer.to_string(),
                    handle: format!("advised:{}", p.id),
                },
                center: Point::new(p.x, p.y),
                diameter: self.diameter_m,
                sigma_m: None,
            })
            .collect()
    }

    /// The text printed by `plansight advise`.
    pub fn render_text(&self) -> String {
        let mut s = String::new();
        let bad: Vec<&str> = self
            .before
            .iter()
            .filter(|v| v.verdict != Verdict::Ok)
            .map(|v| v.task.as_str())
            .collect();
        if bad.is_empty() {
            s.push_str("Every station is already OK: no reflector to add.\n");
            return s;
        }
        let _ = writeln!(
            s,
            "Not OK without new reflectors: {} ({} candidate positions, spacing {:.3} m, Ø {} mm)\n",
            bad.join(", "),
            self.candidates,
            self.spacing_m,
            self.diameter_m * 1e3
        );
        if self.positions.is_empty() {
            s.push_str("No candidate position improves any station.\n");
        }
        for (i, p) in self.positions.iter().enumerate() {
            let _ = writeln!(
                s,
                "{}. {} at x = {:.3} m, y = {:.3} m — rescues: {}; seen from: {}",
                i + 1,
                p.id,
                p.x,
                p.y,
                if p.rescues.is_empty() {
                    "none (improves the worst)".to_string()
                } else {
                    p.rescues.join(", ")
                },
                p.seen_from.join(", ")
            );
        }
        let still: Vec<String> = self
            .after
            .iter()
            .filter(|v| v.verdict != Verdict::Ok)
            .map(|v| format!("{} {}", v.task, v.verdict.name()))
            .collect();
        if still.is_empty() {
            s.push_str("\nWith these, every station is OK.\n");
        } else {
            let _ = writeln!(s, "\nStill not OK: {}", still.join(", "));
        }
        s
    }
}
