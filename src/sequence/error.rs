//! Errors of the task file and its validation against the drawing.

use crate::plan::PlanError;
use std::fmt;
use std::path::PathBuf;

/// Where in the task file a problem is: 1-based line and column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Location {
    /// 1-based line.
    pub line: usize,
    /// 1-based column (in characters).
    pub column: usize,
}

impl Location {
    /// The line and column of byte offset `offset` in `text`.
    pub fn of_offset(text: &str, offset: usize) -> Location {
        let offset = offset.min(text.len());
        let before = &text[..text.floor_char_boundary(offset)];
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        Location { line, column }
    }
}

/// What is wrong with a task file.
///
/// A cause (the OS error, or the drawing's) is the variant's `source()`, not part of
/// its message: print the chain (anyhow's `{:#}`) to see it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SequenceErrorKind {
    /// The file could not be read.
    #[error("cannot read task file")]
    Io(#[source] std::io::Error),
    /// TOML syntax or shape error (unknown key, wrong type, missing key).
    #[error("{0}")]
    Toml(String),
    /// The plan file named in `[plan] file` does not exist.
    #[error("plan file {0} does not exist (paths in [plan] are relative to the task file)")]
    MissingPlan(PathBuf),
    /// The drawing could not be loaded.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The survey file (`[plan] survey`) is unreadable or has a bad row; its
    /// message names the survey file and line.
    #[error(transparent)]
    Survey(#[from] crate::plan::SurveyError),
    /// A bad value in `[plan]`, `[layers]`, `[lidar]` or `[tolerance]`.
    #[error("{0}")]
    BadValue(String),
    /// The file has no `[[task]]`.
    #[error("the task file has no [[task]] entries")]
    NoTasks,
    /// Two tasks share an id.
    #[error("duplicate task id `{id}` (first used at line {first_line})")]
    DuplicateTask {
        /// The id.
        id: String,
        /// Line of its first use.
        first_line: usize,
    },
    /// A task names a station the drawing does not have.
    #[error("task `{task}`: unknown station `{station}`{}", suggest(.suggestions))]
    UnknownStation {
        /// Task id.
        task: String,
        /// The station named.
        station: String,
        /// Close station ids of the drawing.
        suggestions: Vec<String>,
    },
    /// A task gives both or neither of `station` and `pose`, or a station with no heading.
    #[error("task `{task}`: {reason}")]
    BadTaskPose {
        /// Task id.
        task: String,
        /// What is wrong.
        reason: String,
    },
    /// A planned pose lies outside the drawing.
    #[error(
        "task `{task}`: planned position ({x:.3}, {y:.3}) m lies outside the drawing extents ({min_x:.3}, {min_y:.3})..({max_x:.3}, {max_y:.3}) m; wrong units?"
    )]
    StationOutsideExtents {
        /// Task id.
        task: String,
        /// Position x, metres.
        x: f64,
        /// Position y, metres.
        y: f64,
        /// Extents, metres.
        min_x: f64,
        /// Extents, metres.
        min_y: f64,
        /// Extents, metres.
        max_x: f64,
        /// Extents, metres.
        max_y: f64,
    },
    /// A build entry names neither a wall handle nor a wall layer.
    #[error("task `{task}`: `{reference}` is neither a wall handle nor a wall layer of the drawing{}", suggest(.suggestions))]
    UnknownWall {
        /// Task id.
        task: String,
        /// The reference.
        reference: String,
        /// Close wall handles / layers.
        suggestions: Vec<String>,
    },
    /// A wall is built by two tasks (or twice in one).
    #[error(
        "task `{task}`: wall {wall} (via `{reference}`) is already built by task `{first_task}`"
    )]
    WallBuiltTwice {
        /// Task id.
        task: String,
        /// The wall id.
        wall: String,
        /// The reference that named it.
        reference: String,
        /// The task that built it first.
        first_task: String,
    },
}

fn suggest(s: &[String]) -> String {
    if s.is_empty() {
        String::new()
    } else {
        format!(
            "; did you mean {}?",
            s.iter()
                .map(|x| format!("`{x}`"))
                .collect::<Vec<_>>()
                .join(" or ")
        )
    }
}

/// A task-file error: the file, where in it, and what.
#[derive(Debug)]
pub struct SequenceError {
    /// The task file.
    pub path: PathBuf,
    /// Line and column, when the problem has a place in the file.
    pub location: Option<Location>,
    /// What is wrong (boxed: the variants carry names and numbers).
    pub kind: Box<SequenceErrorKind>,
}

impl SequenceError {
    /// An error at an optional place in the task file.
    pub fn new(
        path: &std::path::Path,
        location: Option<Location>,
        kind: SequenceErrorKind,
    ) -> Self {
        SequenceError {
            path: path.to_path_buf(),
            location,
            kind: Box::new(kind),
        }
    }
}

impl fmt::Display for SequenceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.location {
            Some(l) => write!(
                f,
                "{}:{}:{}: {}",
                self.path.display(),
                l.line,
                l.column,
                self.kind
            ),
            None => write!(f, "{}: {}", self.path.display(), self.kind),
        }
    }
}

impl std::error::Error for SequenceError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        // The kind's message is part of this one's: its cause comes next.
        std::error::Error::source(self.kind.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_prints_each_cause_once() {
        let denied = || std::io::Error::from_raw_os_error(13);
        let os = denied().to_string();
        let drawing = PlanError::Io {
            path: "site.dxf".into(),
            source: denied(),
        };
        for (kind, want) in [
            (SequenceErrorKind::Io(denied()), "cannot read task file"),
            (
                SequenceErrorKind::Plan(drawing),
                "cannot read drawing site.dxf",
            ),
        ] {
            let e = SequenceError::new(std::path::Path::new("t.toml"), None, kind);
            assert_eq!(e.to_string(), format!("t.toml: {want}"));
            let chain = format!("{:#}", anyhow::Error::from(e));
            assert_eq!(chain, format!("t.toml: {want}: {os}"));
        }
    }
}
