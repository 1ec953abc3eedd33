//! A mapping's outcome as the survey rows it writes and the table it prints.

use super::{MapStatus, ReflectorMap};
use crate::plan::SurveyRow;
use crate::sequence::Project;
use std::fmt::Write as _;

impl ReflectorMap {
    /// The rows of `reflectors.csv`: surveyed and mapped reflectors.
    pub fn survey_rows(&self, project: &Project) -> Vec<SurveyRow> {
        (self.reflectors.iter())
            .filter_map(|r| {
                Some(SurveyRow {
                    id: r.id.clone(),
                    position: r.written_position()?,
                    sigma_m: r.sigma_m?,
                    new: project
                        .plan
                        .survey
                        .iter()
                        .any(|s| s.id == r.id && s.drawn.is_none()),
                })
            })
            .collect()
    }

    /// The table printed and written: per reflector its status, stations,
    /// offset from the drawing and σ; then the stations and the fit.
    pub fn render_table(&self) -> String {
        let mut s = format!(
            "{:<10} {:<20} {:>8} {:>8} {:>8} {:>8} {:>8}\n",
            "reflector", "status", "stations", "dx [mm]", "dy [mm]", "off [mm]", "σ [mm]"
        );
        for r in &self.reflectors {
            let _ = write!(s, "{:<10} {:<20} {:>8}", r.id, r.status.word(), r.stations);
            match r.offset() {
                Some(o) => {
                    let _ = write!(
                        s,
                        " {:>8.1} {:>8.1} {:>8.1}",
                        o.x * 1000.0,
                        o.y * 1000.0,
                        o.norm() * 1000.0
                    );
                }
                None => {
                    let _ = write!(s, " {:>26}", "-");
                }
            }
            match r.sigma_m {
                Some(v) => {
                    let _ = writeln!(s, " {:>8.2}", v * 1000.0);
                }
                None => s.push_str(&format!(" {:>8}\n", "-")),
            }
        }
        let _ = writeln!(
            s,
            "\n{} sightings from {} stations, {} left out as inconsistent{}",
            self.sightings,
            self.stations.iter().filter(|u| u.pose.is_some()).count(),
            self.rejected,
            self.reduced_chi2
                .map(|r| format!("; χ²/dof {r:.2}"))
                .unwrap_or_default()
                + &self
                    .sightings_variance_factor
                    .map(|f| format!(" with the sightings' variance factor {f:.2}"))
                    .unwrap_or_default()
        );
        if let Some(f) = &self.failure {
            let _ = writeln!(s, "no adjustment: {f}");
        }
        for r in &self.reflectors {
            let why = match &r.status {
                MapStatus::NotSeen => {
                    "no station saw it; the run keeps its drawn position".to_string()
                }
                MapStatus::TooFewStations => format!(
                    "seen from {} station(s), fewer than 2: not written; the run keeps its drawn position",
                    r.stations
                ),
                MapStatus::DirectionNotFixed { sigma_m, direction } => format!(
                    "σ {:.1} mm along ({:.2}, {:.2}), over half its prior's {:.0} mm: the stations do not fix it there; not written",
                    sigma_m * 1000.0,
                    direction[0],
                    direction[1],
                    r.prior_sigma_m * 1000.0
                ),
                _ => continue,
            };
            let _ = writeln!(s, "  {}: {why}", r.id);
        }
        let unmatched: usize = self.stations.iter().map(|u| u.unmatched).sum();
        if unmatched > 0 {
            let _ = writeln!(
                s,
                "  {unmatched} bright detection(s) near no reflector (ghosts, or reflectors neither drawn nor surveyed: survey them as `new`)"
            );
        }
        s
    }
}
