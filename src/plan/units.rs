//! Drawing units and their scale to metres.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Length units a drawing can be in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// No units declared: read as metres unless the task file says otherwise.
    Unitless,
    /// Millimetres.
    Mm,
    /// Centimetres.
    Cm,
    /// Decimetres.
    Dm,
    /// Metres.
    M,
    /// Inches.
    In,
    /// Feet.
    Ft,
    /// US survey feet.
    UsFt,
}

impl Units {
    /// Metres per unit. Unitless drawings are taken as metres.
    pub fn scale_to_m(self) -> f64 {
        match self {
            Units::Unitless | Units::M => 1.0,
            Units::Mm => 0.001,
            Units::Cm => 0.01,
            Units::Dm => 0.1,
            Units::In => 0.0254,
            Units::Ft => 0.3048,
            Units::UsFt => 1200.0 / 3937.0,
        }
    }

    /// From a DXF `$INSUNITS` value; `None` for units no site drawing uses
    /// (miles, parsecs, ...).
    pub fn from_insunits(code: i32) -> Option<Units> {
        Some(match code {
            0 => Units::Unitless,
            1 => Units::In,
            2 => Units::Ft,
            4 => Units::Mm,
            5 => Units::Cm,
            6 => Units::M,
            14 => Units::Dm,
            21 => Units::UsFt,
            _ => return None,
        })
    }

    /// The short name used in task files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Units::Unitless => "unitless",
            Units::Mm => "mm",
            Units::Cm => "cm",
            Units::Dm => "dm",
            Units::M => "m",
            Units::In => "in",
            Units::Ft => "ft",
            Units::UsFt => "usft",
        }
    }
}

impl fmt::Display for Units {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Units {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.trim().to_ascii_lowercase().as_str() {
            "unitless" | "none" => Units::Unitless,
            "mm" | "millimetre" | "millimetres" | "millimeter" | "millimeters" => Units::Mm,
            "cm" | "centimetre" | "centimetres" | "centimeter" | "centimeters" => Units::Cm,
            "dm" | "decimetre" | "decimetres" | "decimeter" | "decimeters" => Units::Dm,
            "m" | "metre" | "metres" | "meter" | "meters" => Units::M,
            "in" | "inch" | "inches" => Units::In,
            "ft" | "foot" | "feet" => Units::Ft,
            "usft" | "us_survey_feet" => Units::UsFt,
            other => {
                return Err(format!(
                    "unknown units `{other}` (use one of mm, cm, dm, m, in, ft, usft, unitless)"
                ));
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names_and_scales() {
        assert_eq!("MM".parse::<Units>().unwrap(), Units::Mm);
        assert_eq!("inches".parse::<Units>().unwrap(), Units::In);
        assert!("furlong".parse::<Units>().is_err());
        assert_eq!(Units::In.scale_to_m(), 0.0254);
        assert_eq!(Units::from_insunits(4), Some(Units::Mm));
        assert_eq!(Units::from_insunits(3), None);
    }
}
