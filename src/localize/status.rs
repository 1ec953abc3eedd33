//! How far one estimator's result can be trusted, worded by the estimator
//! itself, and what it left out.

use serde::{Deserialize, Serialize};
use std::fmt;

/// One estimator's verdict on its own result. `Display` gives the text the
/// station record carries: `ok`, `ok: <note>`, `weak: <reason>`,
/// `degraded: <reason>` or `failed: <reason>`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MethodStatus {
    /// Trustworthy; the note, when there is one, is information (e.g. the
    /// weights MALOBAL gave), not a concern.
    Ok(Option<String>),
    /// A pose, with a reason to distrust it.
    Weak(String),
    /// A pose that cannot verify a placement.
    Degraded(String),
    /// No pose.
    Failed(String),
}

impl MethodStatus {
    /// `ok` without a note.
    pub const OK: MethodStatus = MethodStatus::Ok(None);

    /// True for [`MethodStatus::Ok`].
    pub fn is_ok(&self) -> bool {
        matches!(self, MethodStatus::Ok(_))
    }

    /// This status with `suffix` appended to its text (to its note for `ok`).
    pub fn with_suffix(self, suffix: &str) -> MethodStatus {
        match self {
            MethodStatus::Ok(None) => MethodStatus::Ok(Some(suffix.trim_start().to_string())),
            MethodStatus::Ok(Some(n)) => MethodStatus::Ok(Some(n + suffix)),
            MethodStatus::Weak(r) => MethodStatus::Weak(r + suffix),
            MethodStatus::Degraded(r) => MethodStatus::Degraded(r + suffix),
            MethodStatus::Failed(r) => MethodStatus::Failed(r + suffix),
        }
    }
}

impl fmt::Display for MethodStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MethodStatus::Ok(None) => f.write_str("ok"),
            MethodStatus::Ok(Some(n)) => write!(f, "ok: {n}"),
            MethodStatus::Weak(r) => write!(f, "weak: {r}"),
            MethodStatus::Degraded(r) => write!(f, "degraded: {r}"),
            MethodStatus::Failed(r) => write!(f, "failed: {r}"),
        }
    }
}

impl std::str::FromStr for MethodStatus {
    type Err = String;

    /// Reads back what `Display` wrote.
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, reason) = match s.split_once(": ") {
            Some((k, r)) => (k, Some(r.to_string())),
            None => (s, None),
        };
        match (kind, reason) {
            ("ok", note) => Ok(MethodStatus::Ok(note)),
            ("weak", Some(r)) => Ok(MethodStatus::Weak(r)),
            ("degraded", Some(r)) => Ok(MethodStatus::Degraded(r)),
            ("failed", Some(r)) => Ok(MethodStatus::Failed(r)),
            _ => Err(format!(
                "`{s}` is not a method status (ok, ok: …, weak: …, degraded: … or failed: …)"
            )),
        }
    }
}

// The record carries a status as its text, and reads it back on --resume.
impl Serialize for MethodStatus {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for MethodStatus {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// A reflector or wall left out of an estimate, and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Excluded {
    /// Reflector or wall id.
    pub id: String,
    /// Why, one sentence.
    pub reason: String,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_read_as_the_record_words_them() {
        assert_eq!(MethodStatus::OK.to_string(), "ok");
        assert_eq!(
            MethodStatus::Ok(Some("W = 1".into())).to_string(),
            "ok: W = 1"
        );
        assert_eq!(MethodStatus::Weak("x".into()).to_string(), "weak: x");
        assert_eq!(
            MethodStatus::Degraded("y".into()).to_string(),
            "degraded: y"
        );
        assert_eq!(MethodStatus::Failed("z".into()).to_string(), "failed: z");
        assert_eq!(
            MethodStatus::Failed("z".into())
                .with_suffix(" (more)")
                .to_string(),
            "failed: z (more)"
        );
    }
}
