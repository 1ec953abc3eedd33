//! The scene at task k: what physically stands on site while the robot localizes there.

use crate::plan::{Fixed, Reflector, SitePlan, Wall};

/// What stands on site at one task: fixed structures, reflectors, and the walls
/// built by the tasks before it. Owned, so that later stages can model an
/// as-built site that differs from the drawing (a wall built off-plan, a
/// missing reflector, an unplanned obstacle).
#[derive(Clone, Debug)]
pub struct Scene {
    /// Index of the task in the sequence (0-based).
    pub task_index: usize,
    /// Fixed structures (always present).
    pub fixed: Vec<Fixed>,
    /// Reflector columns.
    pub reflectors: Vec<Reflector>,
    /// Walls standing at this task (built by tasks `0..task_index`).
    pub walls: Vec<Wall>,
}

impl Scene {
    /// The scene made of these walls of `plan` (by index), plus every fixed
    /// structure and reflector.
    pub fn from_plan(plan: &SitePlan, task_index: usize, standing: &[usize]) -> Scene {
        Scene {
            task_index,
            fixed: plan.fixed.clone(),
            reflectors: plan.reflectors.clone(),
            walls: standing.iter().map(|&i| plan.walls[i].clone()).collect(),
        }
    }

    /// The standing wall with this id.
    pub fn wall(&self, id: &str) -> Option<&Wall> {
        self.walls.iter().find(|w| w.id == id)
    }
}
