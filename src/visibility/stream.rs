//! `plansight predict --json`, written task by task as the predictions come:
//! per task what the prediction is (the condition, the counts, the visible
//! reflectors and the visible wall and fixed-structure faces with their
//! intervals), and no wall whose visibility is the same as at the previous
//! task's entry. The schema is in docs/formats.md.
//!
//! # Units
//! Metres and radians, drawing frame; bearings in the robot frame.

use super::predict::{Interval, Prediction, ReflectorState, SurfaceVisibility};
use crate::geom::{Pose, PoseXYT};
use serde::Serialize;
use std::collections::HashMap;
use std::io::{self, Write};

/// Writes `{"tasks": [...]}` to `out`, one task entry a line, each as soon as
/// it is [`push`](Self::push)ed; [`finish`](Self::finish) closes the array.
pub struct PredictionWriter<W: Write> {
    out: W,
    entries: usize,
    /// The previous entry's visible walls and fixed structures, by index.
    walls: HashMap<usize, SurfaceVisibility>,
    fixed: HashMap<usize, SurfaceVisibility>,
}

#[derive(Serialize)]
struct Entry<'a> {
    task: &'a str,
    station: Option<&'a str>,
    pose: PoseXYT,
    condition: super::WorkingCondition,
    reflectors_visible: usize,
    walls_visible: usize,
    walls_standing: usize,
    total_hits: usize,
    beams: usize,
    reflectors: Vec<VisibleReflector<'a>>,
    walls: Vec<VisibleSurface<'a>>,
    walls_unchanged: Vec<&'a str>,
    fixed: Vec<VisibleSurface<'a>>,
    fixed_unchanged: Vec<&'a str>,
}

#[derive(Serialize)]
struct VisibleReflector<'a> {
    id: &'a str,
    hits: usize,
    beams_toward: usize,
    range: f64,
    bearing: f64,
}

#[derive(Serialize)]
struct VisibleSurface<'a> {
    id: &'a str,
    hits: usize,
    visible_fraction: f64,
    intervals: &'a [Interval],
}

impl<W: Write> PredictionWriter<W> {
    /// Starts the document.
    pub fn new(mut out: W) -> io::Result<Self> {
        out.write_all(b"{\"tasks\": [")?;
        Ok(PredictionWriter {
            out,
            entries: 0,
            walls: HashMap::new(),
            fixed: HashMap::new(),
        })
    }

    /// Writes the entry of one task (in sequence order) from its prediction.
    pub fn push(
        &mut self,
        task_id: &str,
        station: Option<&str>,
        pose: &Pose,
        p: &Prediction,
    ) -> io::Result<()> {
        let (walls, walls_unchanged) = changed(&p.walls, &self.walls);
        let (fixed, fixed_unchanged) = changed(&p.fixed, &self.fixed);
        let entry = Entry {
            task: task_id,
            station,
            pose: PoseXYT::from(pose),
            condition: p.condition,
            reflectors_visible: p.reflectors_visible,
            walls_visible: p.walls_visible,
            walls_standing: p.walls.len(),
            total_hits: p.returns,
            beams: p.beams,
            reflectors: (p.reflectors.iter())
                .filter(|r| r.state == ReflectorState::Visible)
                .map(|r| VisibleReflector {
                    id: &r.id,
                    hits: r.hits,
                    beams_toward: r.beams_toward,
                    range: r.range,
                    bearing: r.bearing,
                })
                .collect(),
            walls,
            walls_unchanged,
            fixed,
            fixed_unchanged,
        };
        self.out
            .write_all(if self.entries == 0 { b"\n" } else { b",\n" })?;
        serde_json::to_writer(&mut self.out, &entry)?;
        self.entries += 1;
        // Remember this entry's visible surfaces for the next one.
        for (seen, now) in [(&mut self.walls, &p.walls), (&mut self.fixed, &p.fixed)] {
            seen.clear();
            seen.extend(visible(now).map(|s| (s.index, s.clone())));
        }
        Ok(())
    }

    /// Closes the document and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.write_all(b"\n]}\n")?;
        self.out.flush()?;
        Ok(self.out)
    }
}

/// The surfaces returning at least one beam.
fn visible(v: &[SurfaceVisibility]) -> impl Iterator<Item = &SurfaceVisibility> {
    v.iter().filter(|s| s.hits > 0)
}

/// The visible surfaces of `now` whose visibility differs from the previous
/// entry's (`before`), and the ids of those that are the same.
fn changed<'a>(
    now: &'a [SurfaceVisibility],
    before: &HashMap<usize, SurfaceVisibility>,
) -> (Vec<VisibleSurface<'a>>, Vec<&'a str>) {
    let (mut listed, mut same) = (Vec::new(), Vec::new());
    for s in visible(now) {
        let unchanged = before.get(&s.index).is_some_and(|b| {
            (b.id == s.id && b.hits == s.hits)
                && b.visible_fraction == s.visible_fraction
                && b.intervals == s.intervals
        });
        if unchanged {
            same.push(s.id.as_str());
        } else {
            listed.push(VisibleSurface {
                id: &s.id,
                hits: s.hits,
                visible_fraction: s.visible_fraction,
                intervals: &s.intervals,
            });
        }
    }
    (listed, same)
}
