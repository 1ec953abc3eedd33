//! The true motion as pieces in time: stand still, turn on the spot, drive a
//! straight leg, each at constant rate (no acceleration phases).

use crate::geom::{Point, Pose, pose, wrap_angle};

/// One piece of the motion.
#[derive(Clone, Copy, Debug)]
pub(super) enum Motion {
    /// Standing at a pose.
    Still(Pose),
    /// Turning on the spot at `at` from heading `from` by `by` radians.
    Turn { at: Point, from: f64, by: f64 },
    /// Driving from `from` to `to` facing `heading`.
    Line {
        from: Point,
        to: Point,
        heading: f64,
    },
}

/// A piece over `[t0, t1]`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Piece {
    pub t0: f64,
    pub t1: f64,
    pub motion: Motion,
}

/// The pieces in order, contiguous in time.
#[derive(Clone, Debug, Default)]
pub(super) struct Timeline {
    pub pieces: Vec<Piece>,
}

impl Timeline {
    /// End of the last piece (the start time when empty).
    pub fn end(&self, start: f64) -> f64 {
        self.pieces.last().map_or(start, |p| p.t1)
    }

    fn push(&mut self, start: f64, duration: f64, motion: Motion) {
        let t0 = self.end(start);
        self.pieces.push(Piece {
            t0,
            t1: t0 + duration,
            motion,
        });
    }

    /// Stands at `at` for `duration` seconds.
    pub fn stand(&mut self, start: f64, at: Pose, duration: f64) {
        self.push(start, duration, Motion::Still(at));
    }

    /// Turns on the spot from `at` to `heading` at `rate` rad/s (the short
    /// way); returns the pose reached. Turns under a microradian are skipped.
    pub fn turn_to(&mut self, start: f64, at: Pose, heading: f64, rate: f64) -> Pose {
        let from = at.rotation.angle();
        let by = wrap_angle(heading - from);
        let p = Point::from(at.translation.vector);
        if by.abs() > 1e-6 {
            self.push(start, by.abs() / rate, Motion::Turn { at: p, from, by });
        }
        pose(p.x, p.y, heading)
    }

    /// Turns toward `to`, then drives there at `speed` m/s; returns the pose reached.
    pub fn drive_to(&mut self, start: f64, at: Pose, to: Point, speed: f64, rate: f64) -> Pose {
        let from = Point::from(at.translation.vector);
        let d = (to - from).norm();
        if d < 1e-6 {
            return at;
        }
        let heading = (to.y - from.y).atan2(to.x - from.x);
        self.turn_to(start, at, heading, rate);
        self.push(start, d / speed, Motion::Line { from, to, heading });
        pose(to.x, to.y, heading)
    }

    /// The true pose at `t` (clamped to the timeline's span).
    pub fn pose_at(&self, t: f64) -> Pose {
        let Some(last) = self.pieces.last() else {
            return Pose::identity();
        };
        // The last piece starting at or before t.
        let i = self.pieces.partition_point(|p| p.t0 <= t).saturating_sub(1);
        let p = if t > last.t1 { last } else { &self.pieces[i] };
        let span = p.t1 - p.t0;
        let f = if span > 0.0 {
            ((t - p.t0) / span).clamp(0.0, 1.0)
        } else {
            1.0
        };
        match p.motion {
            Motion::Still(q) => q,
            Motion::Turn { at, from, by } => pose(at.x, at.y, wrap_angle(from + by * f)),
            Motion::Line { from, to, heading } => {
                let q = from + (to - from) * f;
                pose(q.x, q.y, heading)
            }
        }
    }
}
