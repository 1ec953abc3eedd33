//! One 2D lidar scan in the robot frame.

use crate::geom::Point;
use serde::{Deserialize, Serialize};

/// Why a scan is unusable.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum ScanError {
    /// Angles, ranges and intensities differ in length.
    #[error(
        "scan has {angles} angles, {ranges} ranges and {intensities} intensities; they must match"
    )]
    LengthMismatch {
        /// Number of angles.
        angles: usize,
        /// Number of ranges.
        ranges: usize,
        /// Number of intensities.
        intensities: usize,
    },
    /// A beam angle is NaN or infinite.
    #[error("beam {index} has a non-finite angle")]
    BadAngle {
        /// Beam index.
        index: usize,
    },
}

/// A scan: per beam, its angle in the robot frame (radians, 0 = forward,
/// counter-clockwise positive), its range in metres (`NaN` = no return) and its
/// intensity (any scale; `NaN` when the sensor gives none).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    /// Beam angles, radians, robot frame, in scan order.
    pub angles: Vec<f64>,
    /// Ranges in metres; `NaN` for no return.
    pub ranges: Vec<f64>,
    /// Intensities; `NaN` when unknown.
    pub intensities: Vec<f64>,
    /// Acquisition time in seconds, when known.
    pub stamp: Option<f64>,
}

impl Scan {
    /// Builds a scan, turning every non-finite, negative or zero range into a
    /// no-return (`NaN`) so later stages never see a bogus distance.
    pub fn new(
        angles: Vec<f64>,
        mut ranges: Vec<f64>,
        intensities: Vec<f64>,
    ) -> Result<Scan, ScanError> {
        if angles.len() != ranges.len() || angles.len() != intensities.len() {
            return Err(ScanError::LengthMismatch {
                angles: angles.len(),
                ranges: ranges.len(),
                intensities: intensities.len(),
            });
        }
        if let Some(index) = angles.iter().position(|a| !a.is_finite()) {
            return Err(ScanError::BadAngle { index });
        }
        for r in &mut ranges {
            if !(r.is_finite() && *r > 0.0) {
                *r = f64::NAN;
            }
        }
        Ok(Scan {
            angles,
            ranges,
            intensities,
            stamp: None,
        })
    }

    /// Number of beams.
    pub fn len(&self) -> usize {
        self.angles.len()
    }

    /// True for a scan with no beams.
    pub fn is_empty(&self) -> bool {
        self.angles.is_empty()
    }

    /// Number of beams with a return.
    pub fn returns(&self) -> usize {
        self.ranges.iter().filter(|r| r.is_finite()).count()
    }

    /// The end point of beam `i` in the robot frame, if it returned.
    pub fn point(&self, i: usize) -> Option<Point> {
        let r = self.ranges[i];
        r.is_finite()
            .then(|| Point::new(r * self.angles[i].cos(), r * self.angles[i].sin()))
    }

    /// All returned points in the robot frame with their beam index.
    pub fn points(&self) -> Vec<(usize, Point)> {
        (0..self.len())
            .filter_map(|i| self.point(i).map(|p| (i, p)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_ranges_become_no_returns() {
        let s = Scan::new(
            vec![0.0, 0.1, 0.2, 0.3],
            vec![1.0, f64::INFINITY, -2.0, 0.0],
            vec![f64::NAN; 4],
        )
        .unwrap();
        assert_eq!(s.returns(), 1);
        assert!(s.point(1).is_none());
        assert!((s.point(0).unwrap().x - 1.0).abs() < 1e-12);
    }

    #[test]
    fn mismatched_lengths_and_nan_angles_are_errors() {
        assert!(matches!(
            Scan::new(vec![0.0], vec![], vec![]),
            Err(ScanError::LengthMismatch { .. })
        ));
        assert_eq!(
            Scan::new(vec![f64::NAN], vec![1.0], vec![0.0]),
            Err(ScanError::BadAngle { index: 0 })
        );
    }
}
