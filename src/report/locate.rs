//! The text `plansight locate` prints.

use crate::locate::Located;
use std::fmt::Write as _;

impl Located {
    /// The text `plansight locate` prints.
    pub fn render_text(&self) -> String {
        let mut s = String::new();
        let station = self
            .station
            .as_deref()
            .map(|s| format!(" (station {s})"))
            .unwrap_or_default();
        let _ = writeln!(s, "task {}{station}: {}", self.task, self.method);
        let _ = write!(s, "status    {}", self.status.name());
        if !self.reason.is_empty() {
            let _ = write!(s, ": {}", self.reason);
        }
        s.push('\n');
        match &self.pose {
            Some(p) => {
                let _ = writeln!(
                    s,
                    "pose      x = {:.4} m, y = {:.4} m, θ = {:.4}°",
                    p.x,
                    p.y,
                    p.theta.to_degrees()
                );
            }
            None => s.push_str("pose      none\n"),
        }
        if let Some(c) = &self.covariance {
            let sd = |v: f64| v.max(0.0).sqrt();
            let _ = writeln!(
                s,
                "σ         x {:.2} mm, y {:.2} mm, θ {:.4}°",
                sd(c[0][0]) * 1000.0,
                sd(c[1][1]) * 1000.0,
                sd(c[2][2]).to_degrees()
            );
            s.push_str("covariance (x, y, θ; m², m·rad, rad²)\n");
            for row in c {
                let _ = writeln!(
                    s,
                    "          {:>12.4e} {:>12.4e} {:>12.4e}",
                    row[0], row[1], row[2]
                );
            }
        }
        if let Some(i) = self.iterations {
            let _ = writeln!(s, "iterations {i}");
        }
        if let Some(r) = self.residual_m {
            let _ = writeln!(s, "residual  {:.2} mm", r * 1000.0);
        }
        let _ = writeln!(s, "time      {:.3} ms", self.time_ms);
        if !self.reflectors.is_empty() {
            s.push_str("reflectors (residual at this pose)\n");
            for r in &self.reflectors {
                let _ = writeln!(s, "  {:<10} {:>7.2} mm", r.id, r.residual * 1000.0);
            }
        }
        for e in &self.reflectors_excluded {
            let _ = writeln!(s, "  left out {}: {}", e.id, e.reason);
        }
        if !self.walls_used.is_empty() {
            let _ = writeln!(s, "walls     {}", self.walls_used.join(", "));
        }
        for e in &self.walls_excluded {
            let _ = writeln!(s, "  left out {}: {}", e.id, e.reason);
        }
        let p = &self.placement;
        let _ = write!(s, "placement {}", p.verdict.name());
        if let Some(c) = &p.correction {
            let _ = write!(
                s,
                " — correction: forward {:+.1} mm, left {:+.1} mm, turn {:+.3}° ({:.1} mm)",
                c.dx * 1000.0,
                c.dy * 1000.0,
                c.dtheta.to_degrees(),
                c.distance * 1000.0
            );
        }
        s.push('\n');
        for r in &p.reasons {
            let _ = writeln!(s, "  {r}");
        }
        s
    }
}
