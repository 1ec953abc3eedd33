//! The node's run log, `run.jsonl`: the run header, then one line per event —
//! a verdict (the station record `run` writes) or a `built` — each flushed
//! and synced before the service answers, so a node killed at any moment
//! restarts with `--resume` where it stood.

use crate::pipeline::StationRecord;
use crate::report::{LogError, RunHeader, RunLog};
use crate::track::StationWalls;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One line of the node's log after the header.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeEvent {
    /// A `~/verify` answered: the station record.
    Verdict(Box<StationRecord>),
    /// A `~/built`: task `index`'s walls stand.
    Built {
        /// The task's index.
        index: usize,
        /// The task's id.
        task: String,
        /// The stamp of the last scan tracked before the walls went up, s
        /// (`None` before the first scan): later scans see them.
        after_scan: Option<f64>,
        /// What the tracker took into its wall map then (the station's last
        /// OK scan), for a restart to take in again; absent when it
        /// measured no wall.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        walls: Option<Box<StationWalls>>,
    },
}

/// What a log holds: its header, its events, and the byte length of its
/// complete lines (a line cut by a kill is not one).
#[derive(Clone, Debug, PartialEq)]
pub struct NodeLogContents {
    /// The first line.
    pub header: RunHeader,
    /// The events, in order.
    pub events: Vec<NodeEvent>,
    /// Bytes of complete lines.
    pub complete: u64,
}

impl NodeLogContents {
    /// How many tasks are built: the `built` events, which must name tasks
    /// 0, 1, 2, … in order.
    pub fn built(&self) -> Result<usize, String> {
        let mut n = 0;
        for e in &self.events {
            if let NodeEvent::Built { index, task, .. } = e {
                if *index != n {
                    return Err(format!("task {task} built as number {index}, expected {n}"));
                }
                n += 1;
            }
        }
        Ok(n)
    }
}

fn err(path: &Path, message: String) -> LogError {
    LogError {
        path: path.to_path_buf(),
        message,
    }
}

/// Reads a node log.
pub fn read_node_log(path: &Path) -> Result<NodeLogContents, LogError> {
    let bytes = std::fs::read(path).map_err(|e| err(path, e.to_string()))?;
    let mut complete = 0usize;
    let mut header = None;
    let mut events = Vec::new();
    for (n, line) in bytes.split_inclusive(|&b| b == b'\n').enumerate() {
        if !line.ends_with(b"\n") {
            break; // cut by a kill: dropped, and overwritten on resume
        }
        let text = std::str::from_utf8(line)
            .map_err(|_| err(path, format!("line {} is not UTF-8", n + 1)))?;
        if n == 0 {
            header = Some(
                serde_json::from_str::<RunHeader>(text)
                    .map_err(|e| err(path, format!("line 1 is not a run header: {e}")))?,
            );
        } else {
            events.push(
                serde_json::from_str(text)
                    .map_err(|e| err(path, format!("line {}: {e}", n + 1)))?,
            );
        }
        complete += line.len();
    }
    let header = header.ok_or_else(|| err(path, "empty log: no header".into()))?;
    Ok(NodeLogContents {
        header,
        events,
        complete: complete as u64,
    })
}

/// The open log and how many tasks it says are built.
pub struct NodeLog {
    log: RunLog,
}

impl NodeLog {
    /// A new log with `header` (replacing any old one).
    pub fn create(path: &Path, header: &RunHeader) -> Result<NodeLog, LogError> {
        Ok(NodeLog {
            log: RunLog::create(path, header)?,
        })
    }

    /// Continues the log at `path` if it is of the same run (`header`):
    /// returns it, how many tasks it says are built, and the wall
    /// measurements taken in at those `built`s, in order. A missing log
    /// starts afresh.
    pub fn resume(
        path: &Path,
        header: &RunHeader,
    ) -> Result<(NodeLog, usize, Vec<StationWalls>), LogError> {
        if !path.is_file() {
            return Ok((NodeLog::create(path, header)?, 0, Vec::new()));
        }
        let old = read_node_log(path)?;
        if old.header != *header {
            return Err(err(
                path,
                format!(
                    "it is from another run ({}, {}); remove it or start without --resume",
                    old.header.task_file, old.header.source
                ),
            ));
        }
        let built = old.built().map_err(|m| err(path, m))?;
        let walls = (old.events.into_iter())
            .filter_map(|e| match e {
                NodeEvent::Built { walls, .. } => walls.map(|w| *w),
                NodeEvent::Verdict(_) => None,
            })
            .collect();
        Ok((
            NodeLog {
                log: RunLog::reopen(path, old.complete)?,
            },
            built,
            walls,
        ))
    }

    /// Appends an event, synced to disk.
    pub fn append(&mut self, event: &NodeEvent) -> Result<(), LogError> {
        self.log.append_value(event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> RunHeader {
        RunHeader {
            plansight_run: 1,
            task_file: "t.toml".into(),
            seed: 0,
            source: "ros2 node".into(),
            tasks: 3,
        }
    }

    fn built(index: usize) -> NodeEvent {
        NodeEvent::Built {
            index,
            task: format!("T{index}"),
            after_scan: Some(index as f64),
            walls: None,
        }
    }

    #[test]
    fn resume_counts_the_built_tasks_and_drops_a_cut_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.jsonl");
        let mut log = NodeLog::create(&p, &header()).unwrap();
        log.append(&built(0)).unwrap();
        log.append(&built(1)).unwrap();
        drop(log);
        // A kill in the middle of a line.
        let mut bytes = std::fs::read(&p).unwrap();
        bytes.extend_from_slice(b"{\"built\":{\"ind");
        std::fs::write(&p, bytes).unwrap();
        let (mut log, n, walls) = NodeLog::resume(&p, &header()).unwrap();
        assert_eq!(n, 2);
        // A `built` that measured no wall carries none (nor does a log
        // written before `built`s carried them).
        assert!(walls.is_empty());
        log.append(&built(2)).unwrap();
        let c = read_node_log(&p).unwrap();
        assert_eq!(c.events, vec![built(0), built(1), built(2)]);
        assert_eq!(c.built(), Ok(3));
    }

    #[test]
    fn another_runs_log_is_not_resumed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.jsonl");
        NodeLog::create(&p, &header()).unwrap();
        let mut other = header();
        other.source = "ros2 node, another drawing".into();
        let e = NodeLog::resume(&p, &other).err().expect("refused");
        assert!(e.message.contains("another run"), "{e}");
    }

    #[test]
    fn built_out_of_order_is_an_error() {
        let c = NodeLogContents {
            header: header(),
            events: vec![built(0), built(2)],
            complete: 0,
        };
        assert!(c.built().unwrap_err().contains("expected 1"));
    }
}
