//! The run log: JSON Lines, one header line then one [`StationRecord`] per
//! finished station, each flushed and synced to disk before the next station
//! starts, so a killed run loses no finished station.

use crate::pipeline::StationRecord;
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The first line of a run log: what the run was, so `--resume` only continues
/// the same run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunHeader {
    /// Format marker.
    pub plansight_run: u32,
    /// The task file.
    pub task_file: String,
    /// The random seed.
    pub seed: u64,
    /// Where scans come from.
    pub source: String,
    /// Number of tasks.
    pub tasks: usize,
}

/// The run log could not be read or written.
#[derive(Debug, thiserror::Error)]
#[error("run log {}: {message}", path.display())]
pub struct LogError {
    /// The log file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

/// An open run log.
pub struct RunLog {
    path: PathBuf,
    file: File,
}

fn log_err(path: &Path, e: impl std::fmt::Display) -> LogError {
    LogError {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

impl RunLog {
    /// Starts a new log (replacing any old one) with its header.
    pub fn create(path: &Path, header: &RunHeader) -> Result<RunLog, LogError> {
        let file = File::create(path).map_err(|e| log_err(path, e))?;
        let mut log = RunLog {
            path: path.to_path_buf(),
            file,
        };
        log.append_line(&serde_json::to_string(header).map_err(|e| log_err(path, e))?)?;
        Ok(log)
    }

    /// Reopens a log for appending after its last complete line (a line cut by
    /// a kill is dropped).
    pub fn reopen(path: &Path, complete_bytes: u64) -> Result<RunLog, LogError> {
        let file = OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| log_err(path, e))?;
        file.set_len(complete_bytes).map_err(|e| log_err(path, e))?;
        let mut file = file;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0))
            .map_err(|e| log_err(path, e))?;
        Ok(RunLog {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Appends one station, flushed and synced.
    pub fn append(&mut self, record: &StationRecord) -> Result<(), LogError> {
        let line = serde_json::to_string(record).map_err(|e| log_err(&self.path, e))?;
        self.append_line(&line)
    }

    /// Appends any JSON line (the node's events), flushed and synced.
    pub fn append_value<T: Serialize>(&mut self, value: &T) -> Result<(), LogError> {
        let line = serde_json::to_string(value).map_err(|e| log_err(&self.path, e))?;
        self.append_line(&line)
    }

    fn append_line(&mut self, line: &str) -> Result<(), LogError> {
        let mut buf = line.as_bytes().to_vec();
        buf.push(b'\n');
        self.file
            .write_all(&buf)
            .map_err(|e| log_err(&self.path, e))?;
        self.file.flush().map_err(|e| log_err(&self.path, e))?;
        self.file.sync_data().map_err(|e| log_err(&self.path, e))
    }
}

/// Reads a log: its header, the complete station records, and the byte length
/// of the complete part.
pub fn read_log(path: &Path) -> Result<(RunHeader, Vec<StationRecord>, u64), LogError> {
    let bytes = std::fs::read(path).map_err(|e| log_err(path, e))?;
    let mut complete = 0usize;
    let mut header: Option<RunHeader> = None;
    let mut records = Vec::new();
    for (n, line) in bytes.split_inclusive(|&b| b == b'\n').enumerate() {
        if !line.ends_with(b"\n") {
            break; // cut by a kill: ignored, and overwritten on resume
        }
        let text = std::str::from_utf8(line)
            .map_err(|_| log_err(path, format!("line {} is not UTF-8", n + 1)))?;
        if n == 0 {
            header = Some(
                serde_json::from_str(text)
                    .map_err(|e| log_err(path, format!("line 1 is not a run header: {e}")))?,
            );
        } else {
            let r: StationRecord = serde_json::from_str(text)
                .map_err(|e| log_err(path, format!("line {}: {e}", n + 1)))?;
            if r.index != records.len() {
                return Err(log_err(
                    path,
                    format!("line {}: station {} out of order", n + 1, r.index),
                ));
            }
            records.push(r);
        }
        complete += line.len();
    }
    let header = header.ok_or_else(|| log_err(path, "empty log: no header"))?;
    Ok((header, records, complete as u64))
}
