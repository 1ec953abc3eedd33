//! Per wall / fixed structure: hits, visible intervals along the outline and the
//! visible fraction, from one noise-free scan.
//!
//! An interval is the stretch between two consecutive beams that return from
//! the same segment (something thinner than the beam gap could hide in it;
//! at beam resolution that is unknowable). A lone hit is a zero-length interval.

use super::caster::{Hit, Target};
use super::predict::{Interval, SurfaceVisibility};
use crate::geom::{Point, Segment};
use crate::plan::Geometry;
use crate::sequence::Scene;
use std::f64::consts::TAU;

/// Which outlines to summarise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SurfaceKind {
    Wall,
    Fixed,
}

impl SurfaceKind {
    fn index_of(self, t: Target) -> Option<usize> {
        match (self, t) {
            (SurfaceKind::Wall, Target::Wall(i)) | (SurfaceKind::Fixed, Target::Fixed(i)) => {
                Some(i)
            }
            _ => None,
        }
    }
}

/// A raw interval: (item index, segment, t0, t1).
type Raw = (usize, usize, f64, f64);

/// One [`SurfaceVisibility`] per wall (the first `walls` of `scene`'s: those
/// standing) or fixed structure of `scene`, in order.
/// `wraps`: the last beam is adjacent to the first (a 360° scan). `lengths`:
/// the items' outline lengths if known (`Geometry::length` of each, in order;
/// they are computed otherwise).
pub(crate) fn surface_visibility(
    scene: &Scene,
    walls: usize,
    lengths: Option<&[f64]>,
    scan: &[Option<Hit>],
    kind: SurfaceKind,
    min_range: f64,
    wraps: bool,
) -> Vec<SurfaceVisibility> {
    let items: Vec<(&str, &Geometry)> = match kind {
        SurfaceKind::Wall => scene.walls[..walls.min(scene.walls.len())]
            .iter()
            .map(|w| (w.id.as_str(), &w.geometry))
            .collect(),
        SurfaceKind::Fixed => scene
            .fixed
            .iter()
            .map(|f| (f.id.as_str(), &f.geometry))
            .collect(),
    };
    // Returns on this kind: (item, segment, param, is circle).
    let on = |h: &Option<Hit>| {
        let h = h.as_ref().filter(|h| h.range >= min_range)?;
        let i = kind.index_of(h.target).filter(|&i| i < items.len())?;
        let circle = matches!(items[i].1, Geometry::Circle { .. });
        Some((i, h.part, h.param, circle))
    };
    let (hits, mut raw) = runs(scan, items.len(), &on);
    let n = scan.len();
    // A 360° scan: the last and first beams are neighbours too.
    if let (true, Some((i, p, t0, c)), Some((j, q, t1, _))) =
        (wraps && n > 1, on(&scan[0]), on(&scan[n - 1]))
    {
        let (lo, hi) = (t0.min(t1), t0.max(t1));
        if (i, p) == (j, q) && c && hi - lo > 0.5 {
            raw.push((i, p, hi, 1.0));
            raw.push((i, p, 0.0, lo));
        } else if (i, p) == (j, q) {
            raw.push((i, p, lo, hi));
        }
    }
    raw.sort_unstable_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)));
    let length = |i: usize, g: &Geometry| {
        lengths
            .and_then(|l| l.get(i).copied())
            .unwrap_or_else(|| g.length())
    };
    summaries(&items, &hits, merge(raw), length)
}

/// A beam's return on the surfaces summarised: (item, segment, param, is circle).
type OnSurface = Option<(usize, usize, f64, bool)>;

/// Hits per item (of `n_items`) and one raw interval per run of consecutive
/// beams returning from the same segment, in beam order.
fn runs(
    scan: &[Option<Hit>],
    n_items: usize,
    on: &impl Fn(&Option<Hit>) -> OnSurface,
) -> (Vec<usize>, Vec<Raw>) {
    let mut hits = vec![0usize; n_items];
    let mut raw: Vec<Raw> = Vec::new();
    // A run: consecutive beams returning from the same segment (key = item, part).
    // Each run is one interval; a run of one beam is a zero-length interval.
    let mut run: Option<((usize, usize), f64, f64, f64)> = None; // key, lo, hi, last t
    for beam in scan {
        let cur = on(beam);
        if let Some((i, _, _, _)) = cur {
            hits[i] += 1;
        }
        run = match (run, cur) {
            (Some((key, lo, hi, last)), Some((i, part, t, circle))) if key == (i, part) => {
                if circle && (t - last).abs() > 0.5 {
                    // The run crosses a circle's seam at parameter 0 ≡ 1.
                    let (end, start) = if last > t { (1.0, 0.0) } else { (0.0, 1.0) };
                    raw.push((key.0, key.1, lo.min(end), hi.max(end)));
                    Some((key, t.min(start), t.max(start), t))
                } else {
                    Some((key, lo.min(t), hi.max(t), t))
                }
            }
            (old, cur) => {
                if let Some((key, lo, hi, _)) = old {
                    raw.push((key.0, key.1, lo, hi));
                }
                cur.map(|(i, part, t, _)| ((i, part), t, t, t))
            }
        };
    }
    if let Some((key, lo, hi, _)) = run {
        raw.push((key.0, key.1, lo, hi));
    }
    (hits, raw)
}

/// One summary per item from its hits and its merged intervals (sorted by item).
fn summaries(
    items: &[(&str, &Geometry)],
    hits: &[usize],
    merged: Vec<Raw>,
    length: impl Fn(usize, &Geometry) -> f64,
) -> Vec<SurfaceVisibility> {
    let mut out: Vec<SurfaceVisibility> = items
        .iter()
        .enumerate()
        .map(|(i, (id, g))| SurfaceVisibility {
            index: i,
            id: id.to_string(),
            hits: hits[i],
            length: length(i, g),
            visible_fraction: 0.0,
            intervals: Vec::new(),
        })
        .collect();
    let mut segments: Option<(usize, Vec<Segment>)> = None;
    let mut seen = vec![0.0f64; items.len()];
    for (i, part, t0, t1) in merged {
        let g = items[i].1;
        if segments.as_ref().is_none_or(|(k, _)| *k != i) {
            segments = Some((i, g.segments()));
        }
        let segs = &segments.as_ref().expect("just set").1;
        let (from, to, part_len) = match g {
            Geometry::Circle { center, radius } => {
                let at = |t: f64| {
                    center + nalgebra::Vector2::new((TAU * t).cos(), (TAU * t).sin()) * *radius
                };
                (at(t0), at(t1), TAU * radius)
            }
            Geometry::Polyline { .. } => match segs.get(part) {
                Some(s) => (s.at(t0), s.at(t1), s.length()),
                None => (Point::origin(), Point::origin(), 0.0),
            },
        };
        seen[i] += (t1 - t0) * part_len;
        out[i].intervals.push(Interval {
            segment: part,
            t0,
            t1,
            from,
            to,
        });
    }
    for (o, s) in out.iter_mut().zip(seen) {
        if o.length > 0.0 {
            o.visible_fraction = (s / o.length).clamp(0.0, 1.0);
        }
    }
    out
}

/// Merges sorted raw intervals that overlap or touch on the same segment.
fn merge(raw: Vec<Raw>) -> Vec<Raw> {
    let mut out: Vec<Raw> = Vec::with_capacity(raw.len() / 2);
    for r in raw {
        match out.last_mut() {
            Some(last) if (last.0, last.1) == (r.0, r.1) && r.2 <= last.3 + 1e-12 => {
                last.3 = last.3.max(r.3);
            }
            _ => out.push(r),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_joins_overlaps_and_keeps_gaps() {
        let m = merge(vec![
            (0, 0, 0.1, 0.2),
            (0, 0, 0.2, 0.3),
            (0, 0, 0.25, 0.26),
            (0, 0, 0.5, 0.5),
            (0, 1, 0.0, 0.1),
            (1, 0, 0.0, 0.1),
        ]);
        assert_eq!(
            m,
            vec![
                (0, 0, 0.1, 0.3),
                (0, 0, 0.5, 0.5),
                (0, 1, 0.0, 0.1),
                (1, 0, 0.0, 0.1)
            ]
        );
    }
}
