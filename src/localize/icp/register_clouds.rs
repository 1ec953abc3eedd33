//! `plansight icp`: registers a source cloud to a target cloud or to model
//! segments, from files, and times the registration call, so that plansight can
//! be run side by side with `../shared/peers/icp_peers.py` on the same files.
//!
//! Transform convention (as the peers'): the pose maps source points into the
//! target frame, p_t = R(θ) p_s + (x, y). Metres, radians; times in milliseconds.

use super::clouds::{CloudFileError, read_cloud_csv, read_segments_csv};
use super::grid::SegmentGrid;
use super::point_to_line::{IcpError, PointToLineParams, register_points_to_lines};
use super::point_to_point::{
    NeighbourSearch, PointIcpError, PointToPointParams, register_points_to_points,
};
use crate::geom::{Point, Pose, pose};
use serde::Serialize;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Instant;

/// A registration method of `plansight icp`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CloudMethod {
    /// Point-to-line Gauss–Newton against segments (`gb-model`, `point-to-line`).
    PointToLine,
    /// Point-to-point, brute-force neighbours (`all-icp`).
    AllIcp,
    /// Point-to-point, kd-tree neighbours (`all-kdt-icp`).
    AllKdtIcp,
}

impl CloudMethod {
    /// The method's name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            CloudMethod::PointToLine => "gb-model",
            CloudMethod::AllIcp => "all-icp",
            CloudMethod::AllKdtIcp => "all-kdt-icp",
        }
    }
}

impl FromStr for CloudMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "gb-model" | "point-to-line" => Ok(CloudMethod::PointToLine),
            "all-icp" => Ok(CloudMethod::AllIcp),
            "all-kdt-icp" => Ok(CloudMethod::AllKdtIcp),
            _ => Err(format!(
                "unknown method `{s}` (methods: gb-model, point-to-line, all-icp, all-kdt-icp)"
            )),
        }
    }
}

/// An initial pose `X,Y,THETA` (metres, metres, radians).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitPose(pub Pose);

impl FromStr for InitPose {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|f| f.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("`{s}` is not X,Y,THETA (three numbers, metres and radians)"))?;
        match v[..] {
            [x, y, t] if v.iter().all(|c| c.is_finite()) => Ok(InitPose(pose(x, y, t))),
            _ => Err(format!(
                "`{s}` is not X,Y,THETA (three finite numbers, metres and radians)"
            )),
        }
    }
}

/// What to register, and how.
#[derive(Clone, Debug)]
pub struct CloudRegistration {
    /// Source cloud (`x,y`).
    pub source: PathBuf,
    /// Target cloud (`x,y`), for the point-to-point methods.
    pub target: Option<PathBuf>,
    /// Model segments (`x0,y0,x1,y1`), for `gb-model`.
    pub segments: Option<PathBuf>,
    /// Initial guess of target_from_source.
    pub init: Pose,
    /// The method; `None`: `gb-model` with segments, else `all-kdt-icp`.
    pub method: Option<CloudMethod>,
    /// Timed repeats (at least 1).
    pub repeat: usize,
    /// Largest correspondence distance (metres); `None`: the method's default.
    pub max_correspondence_m: Option<f64>,
    /// Iteration limit; `None`: the method's default.
    pub max_iterations: Option<usize>,
    /// Point-to-point methods: Anderson acceleration (the default; `false`
    /// runs the paper's iteration as written).
    pub accelerate: bool,
    /// Point-to-point methods: voxel downsampling of both clouds (the
    /// default; `false` matches every point, as the peers do).
    pub downsample: bool,
}

/// The estimate and its timing.
#[derive(Clone, Debug, Serialize)]
pub struct CloudRegistrationReport {
    /// The method run.
    pub method: &'static str,
    /// Estimated target_from_source: x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// θ, radians.
    pub theta: f64,
    /// Iterations of the last run (for gb-model: Gauss–Newton steps, each O(1)
    /// on a pass's moment matrix; see `passes`).
    pub iterations: usize,
    /// The association passes (the per-point work). For gb-model: coarse
    /// ones on ~200 points, then full ones; for point-to-point ICP, the
    /// nearest-neighbour passes (one per iteration, one per accelerated jump
    /// taken back, and the final pairing).
    pub passes: usize,
    /// True when the step fell below the tolerances.
    pub converged: bool,
    /// Median time of one registration call over the repeats, milliseconds.
    pub median_ms: f64,
    /// One-off preparation outside the timed call (the segment grid), milliseconds.
    pub prep_ms: f64,
    /// Timed repeats.
    pub repeats: usize,
    /// Points in the source cloud.
    pub source_points: usize,
    /// Points in the target cloud, or segments in the model.
    pub target_items: usize,
    /// Point-to-point methods: the source and target points left to match
    /// after voxel downsampling.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kept: Option<(usize, usize)>,
}

impl CloudRegistrationReport {
    /// Two lines of text for a terminal.
    pub fn render_text(&self) -> String {
        format!(
            "{}: x {:.6} m  y {:.6} m  theta {:.7} rad ({:.5}°)  {} iterations, {} passes{}\n\
             median {:.3} ms over {} runs (prep {:.3} ms); {} source points, {} target {}{}\n",
            self.method,
            self.x,
            self.y,
            self.theta,
            self.theta.to_degrees(),
            self.iterations,
            self.passes,
            if self.converged {
                ""
            } else {
                " (not converged)"
            },
            self.median_ms,
            self.repeats,
            self.prep_ms,
            self.source_points,
            self.target_items,
            if self.method == "gb-model" {
                "segments"
            } else {
                "points"
            },
            match self.kept {
                Some((s, t)) => format!(" ({s} and {t} after voxel downsampling)"),
                None => String::new(),
            },
        )
    }
}

/// Why `plansight icp` failed.
///
/// A cause (a file or registration error) is the variant's `source()`, not part of
/// its message: print the chain (anyhow's `{:#}`) to see it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CloudRegistrationError {
    /// A file could not be read or parsed.
    #[error(transparent)]
    File(#[from] CloudFileError),
    /// The method needs a file that was not given.
    #[error("method {method} needs {what}")]
    Missing {
        /// The method.
        method: &'static str,
        /// "--segments SEGMENTS.csv" or "a TARGET.csv".
        what: &'static str,
    },
    /// Point-to-line registration failed.
    #[error("gb-model")]
    PointToLine(#[from] IcpError),
    /// Point-to-point registration failed.
    #[error("point-to-point")]
    PointToPoint(#[from] PointIcpError),
}

/// Reads the files, registers `repeat` times and reports the last estimate with
/// the median time of the registration call (file reading and the segment grid
/// are outside it; the kd-tree build of `all-kdt-icp` is inside, as Open3D's).
pub fn register_cloud_files(
    req: &CloudRegistration,
) -> Result<CloudRegistrationReport, CloudRegistrationError> {
    let method = req.method.unwrap_or(match req.segments {
        Some(_) => CloudMethod::PointToLine,
        None => CloudMethod::AllKdtIcp,
    });
    let source = read_cloud_csv(&req.source)?;
    let repeat = req.repeat.max(1);
    let mut times = Vec::with_capacity(repeat);
    let run = match method {
        CloudMethod::PointToLine => run_point_to_line(req, method, &source, repeat, &mut times)?,
        CloudMethod::AllIcp | CloudMethod::AllKdtIcp => {
            run_point_to_point(req, method, &source, repeat, &mut times)?
        }
    };
    let est = run.pose;
    let (iterations, passes) = run.counts;
    let median_ms = median(&mut times);
    Ok(CloudRegistrationReport {
        method: method.name(),
        x: est.translation.x,
        y: est.translation.y,
        theta: est.rotation.angle(),
        iterations,
        passes,
        converged: run.converged,
        median_ms,
        prep_ms: run.prep_ms,
        repeats: repeat,
        source_points: source.len(),
        target_items: run.target_items,
        kept: run.kept,
    })
}

/// What one method's registration gave.
struct MethodRun {
    pose: Pose,
    /// (iterations, association passes).
    counts: (usize, usize),
    converged: bool,
    /// Time to prepare the target outside the timed call, ms.
    prep_ms: f64,
    /// Segments or points in the target file.
    target_items: usize,
    /// Source and target points after downsampling, when downsampled.
    kept: Option<(usize, usize)>,
}

/// Runs `f` `repeat` times, pushing each run's time (ms) onto `times`.
fn timed(repeat: usize, times: &mut Vec<f64>, f: &mut dyn FnMut()) {
    for _ in 0..repeat {
        let t0 = Instant::now();
        f();
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
}

/// The median of `times` (sorts them).
fn median(times: &mut [f64]) -> f64 {
    times.sort_by(f64::total_cmp);
    let n = times.len();
    if n % 2 == 1 {
        times[n / 2]
    } else {
        0.5 * (times[n / 2 - 1] + times[n / 2])
    }
}

/// gb-model: `source` against the `--segments` file, timed `repeat` times.
fn run_point_to_line(
    req: &CloudRegistration,
    method: CloudMethod,
    source: &[Point],
    repeat: usize,
    times: &mut Vec<f64>,
) -> Result<MethodRun, CloudRegistrationError> {
    let path = req
        .segments
        .as_ref()
        .ok_or(CloudRegistrationError::Missing {
            method: method.name(),
            what: "--segments SEGMENTS.csv",
        })?;
    let segs = read_segments_csv(path)?;
    let params = PointToLineParams {
        initial_gate_m: req.max_correspondence_m.unwrap_or(0.3),
        max_iterations: req.max_iterations.unwrap_or(30),
        ..Default::default()
    };
    let t0 = Instant::now();
    // Thin two-sided faces: a bare segment file says nothing about sides.
    let grid = SegmentGrid::new(
        segs.iter().enumerate().map(|(i, s)| (*s, i)),
        params.initial_gate_m,
        0.05,
    );
    let prep = t0.elapsed().as_secs_f64() * 1e3;
    let mut out = Err(IcpError::BadPrior);
    timed(repeat, times, &mut || {
        out = register_points_to_lines(source, &grid, &req.init, &params);
    });
    let r = out?;
    Ok(MethodRun {
        pose: r.pose,
        counts: (r.iterations, r.associations),
        converged: r.converged,
        prep_ms: prep,
        target_items: segs.len(),
        kept: None,
    })
}

/// all-icp / all-kdt-icp: `source` against the TARGET file, timed `repeat` times.
fn run_point_to_point(
    req: &CloudRegistration,
    method: CloudMethod,
    source: &[Point],
    repeat: usize,
    times: &mut Vec<f64>,
) -> Result<MethodRun, CloudRegistrationError> {
    let path = req.target.as_ref().ok_or(CloudRegistrationError::Missing {
        method: method.name(),
        what: "a TARGET.csv",
    })?;
    let target: Vec<Point> = read_cloud_csv(path)?;
    let defaults = PointToPointParams::default();
    let params = PointToPointParams {
        max_pair_distance_m: req
            .max_correspondence_m
            .unwrap_or(defaults.max_pair_distance_m),
        max_iterations: req.max_iterations.unwrap_or(defaults.max_iterations),
        accelerate: req.accelerate,
        source_voxel_m: if req.downsample {
            defaults.source_voxel_m
        } else {
            0.0
        },
        target_voxel_m: if req.downsample {
            defaults.target_voxel_m
        } else {
            0.0
        },
        search: if method == CloudMethod::AllIcp {
            NeighbourSearch::BruteForce
        } else {
            NeighbourSearch::KdTree
        },
        ..defaults
    };
    let mut out = Err(PointIcpError::BadInput("not run"));
    timed(repeat, times, &mut || {
        out = register_points_to_points(source, &target, &req.init, &params);
    });
    let r = out?;
    Ok(MethodRun {
        pose: r.pose,
        counts: (r.iterations, r.searches),
        converged: r.converged,
        prep_ms: 0.0,
        target_items: target.len(),
        kept: Some(r.kept),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn init_and_method_parse_and_reject_garbage() {
        let p = "1.5,-2,0.1".parse::<InitPose>().unwrap().0;
        assert_eq!((p.translation.x, p.translation.y), (1.5, -2.0));
        assert!((p.rotation.angle() - 0.1).abs() < 1e-15);
        for bad in ["1,2", "1,2,3,4", "a,b,c", "1,inf,0", ""] {
            assert!(bad.parse::<InitPose>().is_err(), "{bad}");
        }
        assert_eq!(
            "point-to-line".parse::<CloudMethod>(),
            Ok(CloudMethod::PointToLine)
        );
        assert_eq!("all-icp".parse::<CloudMethod>(), Ok(CloudMethod::AllIcp));
        let e = "gicp".parse::<CloudMethod>().unwrap_err();
        assert!(e.contains("unknown method `gicp`"), "{e}");
    }
}
