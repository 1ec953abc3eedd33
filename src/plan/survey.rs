//! Surveyed reflector positions (`[plan] survey`): a CSV of `id,x,y[,sigma_mm[,new]]`
//! → the drawing's reflectors moved to where they really stand, with their σ.
//!
//! # Units
//! `x`, `y` in drawing units (the drawing's `$INSUNITS` or `[plan] units`),
//! `sigma_mm` in millimetres; everything stored is metres.
//!
//! # Ids
//! An id must be a drawn reflector's, so a typo (`R07` for `R7`) is an error,
//! not a phantom reflector. A reflector the drawing lacks is written with
//! `new` in the fifth column; it is added at its surveyed position.

use super::{Reflector, SitePlan, Source};
use crate::geom::Point;
use serde::Serialize;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// σ of a surveyed position when the row gives none, millimetres: what a
/// total station on a site grid gives at tens of metres.
pub const DEFAULT_SURVEY_SIGMA_MM: f64 = 1.0;

/// A surveyed position further than this from its drawn one is probably
/// another reflector's (a swapped id), metres.
pub const SURVEY_OFFSET_WARN_M: f64 = 0.5;

/// Survey files larger than this are not a reflector list.
const MAX_SURVEY_BYTES: u64 = 4 << 20;

/// Layer name given to reflectors a survey adds.
pub const SURVEY_LAYER: &str = "(survey)";

/// One surveyed reflector, as applied to the plan.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SurveyedReflector {
    /// Reflector id.
    pub id: String,
    /// 1-based line of the survey file.
    pub line: usize,
    /// Where the drawing put it, metres; `None` for a `new` reflector.
    pub drawn: Option<Point>,
    /// Where it was surveyed, metres.
    pub surveyed: Point,
    /// σ of the surveyed position (isotropic), metres.
    pub sigma_m: f64,
}

impl SurveyedReflector {
    /// Distance from the drawn position, metres; `None` for a new reflector.
    pub fn offset_m(&self) -> Option<f64> {
        self.drawn.map(|d| (self.surveyed - d).norm())
    }

    /// A sentence when it stands over [`SURVEY_OFFSET_WARN_M`] from its
    /// drawn position: more likely another reflector's id than a mounting error.
    pub fn warning(&self) -> Option<String> {
        let d = self.offset_m().filter(|d| *d > SURVEY_OFFSET_WARN_M)?;
        Some(format!(
            "survey line {}: reflector {} stands {d:.3} m from its drawn position (over {SURVEY_OFFSET_WARN_M} m: wrong id?)",
            self.line, self.id
        ))
    }
}

/// What is wrong with a survey file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SurveyErrorKind {
    /// The file could not be read.
    #[error("cannot read the survey file")]
    Io(#[source] std::io::Error),
    /// The file is too large to be a reflector list (or never ends: a device).
    #[error("the survey file is larger than {MAX_SURVEY_BYTES} bytes; a reflector list never is")]
    TooLarge,
    /// A row has the wrong number of fields.
    #[error("expected `id,x,y[,sigma_mm[,new]]`, got {0} field(s)")]
    Fields(usize),
    /// A field is not what it should be.
    #[error("{0}")]
    BadValue(String),
    /// An id the drawing does not have, without `new`.
    #[error(
        "unknown reflector id `{id}`: not in the drawing{}; for a reflector the drawing lacks, write `new` in the fifth column",
        suggest(.suggestions)
    )]
    UnknownId {
        /// The id.
        id: String,
        /// Close drawn ids.
        suggestions: Vec<String>,
    },
    /// A `new` id that the drawing already has.
    #[error("reflector `{0}` is marked `new` but the drawing has it; remove `new`")]
    NotNew(String),
    /// An id listed twice.
    #[error("duplicate reflector id `{id}` (first at line {first_line})")]
    Duplicate {
        /// The id.
        id: String,
        /// The line of its first row.
        first_line: usize,
    },
    /// An id the drawing gives to several reflectors.
    #[error("the drawing has {0} reflectors with id `{1}`; a survey cannot tell them apart")]
    Ambiguous(usize, String),
}

fn suggest(s: &[String]) -> String {
    if s.is_empty() {
        String::new()
    } else {
        let names: Vec<String> = s.iter().map(|x| format!("`{x}`")).collect();
        format!(" (did you mean {}?)", names.join(" or "))
    }
}

/// A survey-file error: the file, the line and what.
#[derive(Debug)]
pub struct SurveyError {
    /// The survey file.
    pub path: PathBuf,
    /// 1-based line, when the problem has one.
    pub line: Option<usize>,
    /// What is wrong.
    pub kind: SurveyErrorKind,
}

impl std::fmt::Display for SurveyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}: {}", self.path.display(), self.kind),
            None => write!(f, "{}: {}", self.path.display(), self.kind),
        }
    }
}

impl std::error::Error for SurveyError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        // The kind's message is part of this one's: its cause comes next.
        std::error::Error::source(&self.kind)
    }
}

/// A parsed row.
struct Row {
    line: usize,
    id: String,
    x: f64,
    y: f64,
    sigma_mm: f64,
    new: bool,
}

/// Reads the survey at `path` and applies it to `plan` (see [`apply_survey`]).
pub fn load_survey(path: &Path, plan: &mut SitePlan) -> Result<(), SurveyError> {
    let err = |kind| SurveyError {
        path: path.to_path_buf(),
        line: None,
        kind,
    };
    // Read through a limit, not by the reported size: a device or a pipe
    // (`/dev/zero`) reports 0 bytes and never ends.
    let file = std::fs::File::open(path).map_err(|e| err(SurveyErrorKind::Io(e)))?;
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(
        &mut std::io::Read::take(file, MAX_SURVEY_BYTES + 1),
        &mut bytes,
    )
    .map_err(|e| err(SurveyErrorKind::Io(e)))?;
    if bytes.len() as u64 > MAX_SURVEY_BYTES {
        return Err(err(SurveyErrorKind::TooLarge));
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        let line = 1 + e.as_bytes()[..e.utf8_error().valid_up_to()]
            .iter()
            .filter(|b| **b == b'\n')
            .count();
        SurveyError {
            path: path.to_path_buf(),
            line: Some(line),
            kind: SurveyErrorKind::BadValue("not UTF-8 text".into()),
        }
    })?;
    apply_survey(path, &text, plan)
}

/// Applies survey text (as read from `path`) to `plan`: each drawn reflector
/// listed moves to its surveyed position and carries its σ
/// ([`Reflector::sigma_m`]); `new` rows are added. Records each row in
/// [`SitePlan::survey`] and warns (in [`SitePlan::warnings`]) of offsets over
/// [`SURVEY_OFFSET_WARN_M`]. On error the plan is unchanged. Never panics.
pub fn apply_survey(path: &Path, text: &str, plan: &mut SitePlan) -> Result<(), SurveyError> {
    let at = |line: usize, kind| SurveyError {
        path: path.to_path_buf(),
        line: Some(line),
        kind,
    };
    let rows = parse(text).map_err(|(l, k)| at(l, k))?;
    let mut by_id: HashMap<&str, Vec<usize>> = HashMap::new();
    for (i, r) in plan.reflectors.iter().enumerate() {
        by_id.entry(r.id.as_str()).or_default().push(i);
    }
    let mut first: HashMap<&str, usize> = HashMap::new();
    // Checked in full before anything changes: an error leaves the plan as drawn.
    let mut targets: Vec<Option<usize>> = Vec::with_capacity(rows.len());
    for r in &rows {
        if let Some(&first_line) = first.get(r.id.as_str()) {
            let kind = SurveyErrorKind::Duplicate {
                id: r.id.clone(),
                first_line,
            };
            return Err(at(r.line, kind));
        }
        first.insert(&r.id, r.line);
        match (by_id.get(r.id.as_str()).map(Vec::as_slice), r.new) {
            (Some([i]), false) => targets.push(Some(*i)),
            (Some(many), false) => {
                return Err(at(
                    r.line,
                    SurveyErrorKind::Ambiguous(many.len(), r.id.clone()),
                ));
            }
            (Some(_), true) => return Err(at(r.line, SurveyErrorKind::NotNew(r.id.clone()))),
            (None, true) => targets.push(None),
            (None, false) => {
                let suggestions = closest(&r.id, plan.reflectors.iter().map(|r| r.id.as_str()));
                let kind = SurveyErrorKind::UnknownId {
                    id: r.id.clone(),
                    suggestions,
                };
                return Err(at(r.line, kind));
            }
        }
    }
    let diameter = crate::landmarks::nominal_diameter(&plan.reflectors).unwrap_or(0.06);
    let s = plan.scale_to_m;
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    for (r, target) in rows.iter().zip(targets) {
        let surveyed = Point::new(r.x * s, r.y * s);
        let sigma_m = r.sigma_mm / 1000.0;
        let drawn = match target {
            Some(i) => {
                let refl = &mut plan.reflectors[i];
                let drawn = refl.center;
                refl.center = surveyed;
                refl.sigma_m = Some(sigma_m);
                Some(drawn)
            }
            None => {
                plan.reflectors.push(Reflector {
                    id: r.id.clone(),
                    source: Source {
                        layer: SURVEY_LAYER.into(),
                        handle: format!("{name}:{}", r.line),
                    },
                    center: surveyed,
                    diameter,
                    sigma_m: Some(sigma_m),
                });
                plan.extents.extend(&surveyed);
                None
            }
        };
        let row = SurveyedReflector {
            id: r.id.clone(),
            line: r.line,
            drawn,
            surveyed,
            sigma_m,
        };
        plan.warnings.extend(row.warning());
        plan.survey.push(row);
    }
    Ok(())
}

/// The rows of a survey file; a header line (first field `id`), blank lines
/// and `#` comments are skipped.
fn parse(text: &str) -> Result<Vec<Row>, (usize, SurveyErrorKind)> {
    let mut rows = Vec::new();
    let mut seen_data = false;
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let body = raw.split('#').next().unwrap_or("").trim();
        if body.is_empty() {
            continue;
        }
        let f: Vec<&str> = body.split(',').map(str::trim).collect();
        if !seen_data && rows.is_empty() && f[0].eq_ignore_ascii_case("id") {
            seen_data = true;
            continue;
        }
        seen_data = true;
        if !(3..=5).contains(&f.len()) {
            return Err((line, SurveyErrorKind::Fields(f.len())));
        }
        let bad = |m: String| (line, SurveyErrorKind::BadValue(m));
        if f[0].is_empty() {
            return Err(bad("the id is empty".into()));
        }
        let num = |name: &str, v: &str| -> Result<f64, (usize, SurveyErrorKind)> {
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(bad(format!("{name} `{v}` is not a finite number"))),
            }
        };
        let x = num("x", f[1])?;
        let y = num("y", f[2])?;
        let sigma_mm = match f.get(3) {
            None | Some(&"") => DEFAULT_SURVEY_SIGMA_MM,
            Some(v) => {
                let s = num("sigma_mm", v)?;
                // Zero would claim an exact survey; over a metre is no survey.
                if !(s > 0.0 && s <= 1000.0) {
                    return Err(bad(format!(
                        "sigma_mm must be over 0 and at most 1000 mm, got {v}"
                    )));
                }
                s
            }
        };
        let new = match f.get(4) {
            None | Some(&"") => false,
            Some(v) if v.eq_ignore_ascii_case("new") => true,
            Some(v) => {
                return Err(bad(format!("the fifth field may only be `new`, got `{v}`")));
            }
        };
        rows.push(Row {
            line,
            id: f[0].to_string(),
            x,
            y,
            sigma_mm,
            new,
        });
    }
    Ok(rows)
}

/// Up to three ids close to `id`: equal but for case and leading zeros
/// (`r07` for `R7`) first, then by Jaro–Winkler on that normal form.
fn closest<'a>(id: &str, candidates: impl Iterator<Item = &'a str>) -> Vec<String> {
    let key = normal_id(id);
    let mut scored: Vec<(f64, &str)> = candidates
        .map(|c| {
            let k = normal_id(c);
            let score = if k == key {
                2.0
            } else {
                strsim::jaro_winkler(&key, &k)
            };
            (score, c)
        })
        .filter(|(s, _)| *s > 0.8)
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    scored.dedup_by(|a, b| a.1 == b.1);
    scored
        .into_iter()
        .take(3)
        .map(|(_, c)| c.to_string())
        .collect()
}

/// Lower case, with leading zeros of each digit run dropped.
fn normal_id(id: &str) -> String {
    let mut out = String::with_capacity(id.len());
    let mut prev_digit = false;
    let chars: Vec<char> = id.to_lowercase().chars().collect();
    for (i, &c) in chars.iter().enumerate() {
        let next_digit = chars.get(i + 1).is_some_and(char::is_ascii_digit);
        if c == '0' && !prev_digit && next_digit {
            continue;
        }
        prev_digit = c.is_ascii_digit();
        out.push(c);
    }
    out
}

/// The surveyed reflectors as a text table: id, line, surveyed position,
/// offset from the drawing (dx, dy, distance) in millimetres and σ.
pub fn survey_table(rows: &[SurveyedReflector]) -> String {
    let mut s = format!(
        "{:<10} {:>5} {:>10} {:>10} {:>8} {:>8} {:>8} {:>6}\n",
        "reflector", "line", "x [m]", "y [m]", "dx [mm]", "dy [mm]", "off [mm]", "σ [mm]"
    );
    for r in rows {
        let _ = write!(
            s,
            "{:<10} {:>5} {:>10.4} {:>10.4} ",
            r.id, r.line, r.surveyed.x, r.surveyed.y
        );
        match r.drawn {
            Some(d) => {
                let o = r.surveyed - d;
                let _ = write!(
                    s,
                    "{:>8.1} {:>8.1} {:>8.1}",
                    o.x * 1000.0,
                    o.y * 1000.0,
                    o.norm() * 1000.0
                );
            }
            None => {
                let _ = write!(s, "{:>26}", "new (not drawn)");
            }
        }
        let _ = writeln!(s, " {:>6.2}", r.sigma_m * 1000.0);
    }
    s
}

/// One row to write in the survey format.
#[derive(Clone, Debug, PartialEq)]
pub struct SurveyRow {
    /// Reflector id.
    pub id: String,
    /// Position, metres.
    pub position: Point,
    /// σ (isotropic), metres.
    pub sigma_m: f64,
    /// True for a reflector the drawing lacks.
    pub new: bool,
}

/// `rows` as survey-file text in drawing units (`scale_to_m` metres per
/// unit), with a header and a comment line `comment`.
pub fn survey_text(rows: &[SurveyRow], scale_to_m: f64, comment: &str) -> String {
    let mut s = String::new();
    for c in comment.lines() {
        let _ = writeln!(s, "# {c}");
    }
    s.push_str("id,x,y,sigma_mm\n");
    // Enough digits for 0.01 mm in any unit from millimetres to metres.
    let digits = (-(1e-5 / scale_to_m).log10()).ceil().clamp(0.0, 9.0) as usize;
    for r in rows {
        let _ = write!(
            s,
            "{},{:.digits$},{:.digits$},{:.3}",
            r.id,
            r.position.x / scale_to_m,
            r.position.y / scale_to_m,
            r.sigma_m * 1000.0
        );
        s.push_str(if r.new { ",new\n" } else { "\n" });
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_parse_with_header_comments_and_defaults() {
        let rows = parse("# surveyed 12 May\nid,x,y,sigma_mm\n\nR1, 1.5, 2 ,0.5\nR2,3,4 # no sigma\nR9,5,6,,new\n").unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!((rows[0].line, rows[0].sigma_mm), (4, 0.5));
        assert_eq!(rows[1].sigma_mm, DEFAULT_SURVEY_SIGMA_MM);
        assert!(rows[2].new && !rows[1].new);
    }

    #[test]
    fn bad_rows_name_their_line() {
        for (text, line, what) in [
            ("R1,1,x\n", 1, "y `x`"),
            ("id,x,y\nR1,1\n", 2, "2 field"),
            ("R1,1,2,0\n", 1, "sigma_mm"),
            ("R1,1,2,-3\n", 1, "sigma_mm"),
            ("R1,1,2,1,old\n", 1, "fifth"),
            ("R1,nan,2\n", 1, "finite"),
            // A header is only allowed first.
            ("R1,1,2\nid,x,y\n", 2, "x `x`"),
        ] {
            let (l, k) = parse(text).err().unwrap();
            assert_eq!(l, line, "{text}");
            assert!(k.to_string().contains(what), "{text}: {k}");
        }
    }

    #[test]
    fn a_zero_padded_id_suggests_the_drawn_one() {
        let ids = ["R1", "R7", "R10", "COL-3"];
        assert_eq!(closest("r07", ids.into_iter()), ["R7"]);
        assert_eq!(normal_id("R007-0"), "r7-0");
        assert_eq!(closest("COL-03", ids.into_iter()), ["COL-3"]);
    }

    #[test]
    fn written_text_reads_back() {
        let rows = [SurveyRow {
            id: "R1".into(),
            position: Point::new(1.23456, -7.5),
            sigma_m: 0.0012,
            new: true,
        }];
        let text = survey_text(&rows, 0.001, "mapped");
        let back = parse(&text).unwrap();
        assert_eq!(back.len(), 1);
        assert!((back[0].x - 1234.56).abs() < 1e-9 && back[0].y == -7500.0);
        assert!((back[0].sigma_mm - 1.2).abs() < 1e-9 && back[0].new);
    }
}
