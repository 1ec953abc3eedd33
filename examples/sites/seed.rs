//! The seed site: the ongoing-scene experiment of Xu et al. 2020 (§4, Table 1),
//! reconstructed at 1:1 in millimetres.
//!
//! Four reflectors stand at the corners of a 2240 × 1970 mm rectangle whose
//! lower-left corner is the global origin. The robot works on the line
//! y = 985 mm at the six stations of Table 1 and builds, clockwise, a ring of
//! six white plates (30 mm thick) around that line, one per task. The plates
//! of a task go up after the robot has localized there, so the scene at task k
//! holds the plates of tasks 0..k: b sees every reflector (working condition
//! 1), c, e, g and i lose some behind the plates (condition 2), and at k the
//! plates hide them all (condition 3).

use super::{At, Build, Note, Outline, Site, Task, marker, rect};

/// Plate thickness, mm.
const T: f64 = 30.0;
/// Inner faces of the plate ring: x 700..1540, y 800..1170.
const X0: f64 = 700.0;
const X1: f64 = 1540.0;
const Y0: f64 = 800.0;
const Y1: f64 = 1170.0;
/// Where the top and bottom edges are split between two tasks.
const X_TOP_SPLIT: f64 = 1050.0;
const X_BOTTOM_SPLIT: f64 = 1150.0;

fn plate(layer: &'static str, tag: &'static str, points: Vec<[f64; 2]>) -> Outline {
    Outline { layer, tag, points }
}

/// The site definition.
pub fn site() -> Site {
    // The thickness goes outward. Top and bottom plates run over the corners,
    // the side plates stop at them, so outlines abut and never overlap.
    let walls = vec![
        plate("WALL-P1", "P1", rect(X0 - T, X_TOP_SPLIT, Y1, Y1 + T)),
        plate("WALL-P2", "P2", rect(X_TOP_SPLIT, X1 + T, Y1, Y1 + T)),
        plate("WALL-P3", "P3", rect(X1, X1 + T, Y0, Y1)),
        plate("WALL-P4", "P4", rect(X_BOTTOM_SPLIT, X1 + T, Y0 - T, Y0)),
        plate("WALL-P5", "P5", rect(X0 - T, X_BOTTOM_SPLIT, Y0 - T, Y0)),
        plate("WALL-P6", "P6", rect(X0 - T, X0, Y0, Y1)),
    ];
    // Table 1 of the paper: x, y in mm, θ in rad (-3.14 is a measured heading, not π).
    #[allow(clippy::approx_constant)]
    let stations = vec![
        marker("b", 886.0, 985.0, 2.41),
        marker("c", 886.0, 985.0, 0.84),
        marker("e", 1118.0, 985.0, 0.0),
        marker("g", 1355.0, 985.0, -0.94),
        marker("i", 1355.0, 985.0, -2.51),
        marker("k", 1118.0, 985.0, -3.14),
    ];
    let task = |id, layer, note| Task {
        id,
        at: At::Station(id),
        build: vec![Build::Layer(layer)],
        note,
    };
    Site {
        name: "seed-site",
        about: &[
            "plansight task file: the seed site. The ongoing-scene experiment of Xu, Guo, Song & Zeng,",
            "\"Robust Localization of the Mobile Robot Driven by Lidar Measurement and Matching for",
            "Ongoing Scene\", Appl. Sci. 10 (2020) 6152, section 4 and Table 1, rebuilt at 1:1 in mm:",
            "a 1666 x 1100 mm site, four reflectors R1..R4 at the corners of a 2240 x 1970 mm",
            "rectangle (R1 = global origin), the six measured robot locations b..k on the line",
            "y = 985 mm, and six 30 mm white plates built clockwise around it, one per location.",
        ],
        layers: vec![
            ("WALL-P1", 1),
            ("WALL-P2", 1),
            ("WALL-P3", 1),
            ("WALL-P4", 1),
            ("WALL-P5", 1),
            ("WALL-P6", 1),
            ("REFLECTORS", 4),
            ("STATIONS", 3),
            ("SITE-BOUNDARY", 8),
            ("ANNO-WORKLINE", 8),
        ],
        walls,
        fixed: vec![],
        reflector_diameter: 60.0,
        reflectors: vec![
            marker("R1", 0.0, 0.0, 0.0),
            marker("R2", 2240.0, 0.0, 0.0),
            marker("R3", 2240.0, 1970.0, 0.0),
            marker("R4", 0.0, 1970.0, 0.0),
        ],
        stations,
        glyph_mm: 120.0,
        notes: vec![
            // The paper's 1666 x 1100 mm site, centred on the station line.
            Note::Outline("SITE-BOUNDARY", rect(287.0, 1953.0, 435.0, 1535.0)),
            Note::Line("ANNO-WORKLINE", [287.0, 985.0], [1953.0, 985.0]),
        ],
        tasks: vec![
            task(
                "b",
                "WALL-P1",
                "b: initial location, no plates yet: all four reflectors (condition 1).",
            ),
            task("c", "WALL-P2", "c: P1 stands and hides R4 (condition 2)."),
            task(
                "e",
                "WALL-P3",
                "e: the top edge P1+P2 hides R3 and R4 (condition 2).",
            ),
            task(
                "g",
                "WALL-P4",
                "g: P1..P3 stand; R1 and R2 still visible below (condition 2).",
            ),
            task(
                "i",
                "WALL-P5",
                "i: P4 hides R2 as well; only R1 is left (condition 2).",
            ),
            task(
                "k",
                "WALL-P6",
                "k: P5 closes the bottom: no reflector visible, plates only (condition 3).",
            ),
        ],
        lidar: vec![
            (
                "angular_resolution_deg",
                "0.17".into(),
                "the paper's sensor",
            ),
            ("first_beam_deg", "-180.0".into(), "first beam, robot frame"),
            ("fov_deg", "360.0".into(), "full circle"),
            ("max_range_m", "30.0".into(), "longest range"),
            ("range_sigma_m", "0.010".into(), "range noise, 1 sigma"),
            (
                "intensity_threshold",
                "200.0".into(),
                "reflector film returns at or above this",
            ),
        ],
        tolerance: (10.0, 0.5),
        wall_mm: Some((
            0.0,
            "the lab's plates stand where drawn (the paper's setting)",
        )),
        explicit_layers: true,
    }
}
