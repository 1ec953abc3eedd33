//! The hidden corner: a 12 × 8 m site built to fail `plansight check`, in
//! millimetres.
//!
//! Four 100 mm reflectors stand at the site corners, two 400 mm columns west.
//! A corridor (two 150 mm walls, inner faces y = 3000 and 4500, x 4000..12000)
//! goes up first. The third task localizes in the corridor: its walls hide all
//! four reflectors, the columns are outside the view through its open ends,
//! and the walls in view are two parallel faces — nothing fixes x along the
//! corridor. `plansight check` reports that station UNLOCALIZABLE on day one;
//! `plansight advise --add 1` finds the reflector that fixes it.

use super::{At, Build, Outline, Site, Task, marker, rect};
use std::f64::consts::FRAC_PI_2;

fn outline(layer: &'static str, tag: &'static str, points: Vec<[f64; 2]>) -> Outline {
    Outline { layer, tag, points }
}

/// The site definition.
pub fn site() -> Site {
    use Build::Wall;
    let task = |id, station, build, note| Task {
        id,
        at: At::Station(station),
        build,
        note,
    };
    Site {
        name: "hidden-corner",
        about: &[
            "plansight task file: the hidden corner, a site built to fail `plansight check`.",
            "A 12 x 8 m site, four 100 mm reflectors at its corners, two columns. A corridor goes",
            "up first; at task T3 the robot stands inside it: the corridor walls hide every",
            "reflector and show only two parallel faces, so nothing fixes x along the corridor.",
            "`plansight check` reports T3 UNLOCALIZABLE; `plansight advise --add 1` fixes it.",
        ],
        layers: vec![
            ("WALL-CORRIDOR", 1),
            ("WALL-ROOM", 1),
            ("COLUMNS", 8),
            ("REFLECTORS", 4),
            ("STATIONS", 3),
        ],
        walls: vec![
            outline("WALL-CORRIDOR", "CS", rect(4000.0, 12000.0, 2850.0, 3000.0)),
            outline("WALL-CORRIDOR", "CN", rect(4000.0, 12000.0, 4500.0, 4650.0)),
            outline("WALL-ROOM", "RM", rect(500.0, 2500.0, 5400.0, 5550.0)),
        ],
        fixed: vec![
            outline("COLUMNS", "C1", rect(2800.0, 3200.0, 1300.0, 1700.0)),
            outline("COLUMNS", "C2", rect(2800.0, 3200.0, 6300.0, 6700.0)),
        ],
        reflector_diameter: 100.0,
        reflectors: vec![
            marker("R1", 0.0, 0.0, 0.0),
            marker("R2", 12000.0, 0.0, 0.0),
            marker("R3", 12000.0, 8000.0, 0.0),
            marker("R4", 0.0, 8000.0, 0.0),
        ],
        stations: vec![
            marker("A", 2000.0, 4000.0, 0.0),
            marker("B", 6000.0, 1500.0, 0.0),
            marker("C", 9000.0, 3750.0, 0.0),
            marker("D", 1500.0, 7000.0, -FRAC_PI_2),
        ],
        glyph_mm: 400.0,
        notes: vec![],
        tasks: vec![
            task(
                "T1",
                "A",
                vec![Wall("CS")],
                "T1: open site, all four reflectors; builds the south corridor wall.",
            ),
            task(
                "T2",
                "B",
                vec![Wall("CN")],
                "T2: south of the corridor: R1, R2, the columns and the new wall; builds the north corridor wall.",
            ),
            task(
                "T3",
                "C",
                vec![Wall("RM")],
                "T3: inside the corridor: no reflector in view, two parallel faces only (UNLOCALIZABLE).",
            ),
            task(
                "T4",
                "D",
                vec![],
                "T4: north-west, beside the new room wall: R3, R4, a column; builds nothing.",
            ),
        ],
        lidar: vec![
            (
                "angular_resolution_deg",
                "0.1".into(),
                "a 0.1° navigation lidar, as on the demo floor",
            ),
            ("max_range_m", "30.0".into(), "default"),
            ("range_sigma_m", "0.010".into(), "range noise, 1 sigma"),
        ],
        tolerance: (10.0, 0.5),
        wall_mm: None,
        explicit_layers: false,
    }
}
