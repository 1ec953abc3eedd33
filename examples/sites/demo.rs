//! The demo floor: one storey of a 24 × 14 m masonry building under
//! construction, in millimetres.
//!
//! Layout (outer faces x 0..24000, y 0..14000):
//! - 240 mm outer walls in ten sections, with a west entrance (y 6400..7600),
//!   an east exit (y 6500..7500), a south door (x 16500..17500) and a north
//!   door (x 5000..6000);
//! - a 2.4 m corridor along y 5800..8200 between two 175 mm corridor walls,
//!   each with a door to every room;
//! - 115 mm partitions: three south (x 6000, 12000, 18000), two north (x 8000, 16000);
//! - three 300 × 300 mm columns on the corridor axis and an existing stair core
//!   (x 19000..22000, y 10500..13000) in the north-east room;
//! - seven 100 mm reflector columns: four outside the corners, three in the corridor.
//!
//! Order: the outer shell section by section (south, east, north, west), then
//! the corridor walls, then the partitions. Once the shell stands, the outside
//! reflectors are gone; once the corridor walls stand, the room stations see at
//! most the odd corridor reflector through a door and rely on the walls.

use super::{At, Build, Note, Outline, Site, Task, marker, rect};
use std::f64::consts::{FRAC_PI_2, PI};

const OUTER: f64 = 240.0;
const CORRIDOR: f64 = 175.0;
const PARTITION: f64 = 115.0;
const W: f64 = 24000.0;
const H: f64 = 14000.0;
/// Corridor walls: south one y 5625..5800, north one y 8200..8375.
const CS: (f64, f64) = (5800.0 - CORRIDOR, 5800.0);
const CN: (f64, f64) = (8200.0, 8200.0 + CORRIDOR);

fn wall(layer: &'static str, tag: &'static str, points: Vec<[f64; 2]>) -> Outline {
    Outline { layer, tag, points }
}

/// A wall along x at `y0..y1` from `x0` to `x1`, split at the door gaps `doors`.
fn run_x(
    layer: &'static str,
    tags: &[&'static str],
    x0: f64,
    x1: f64,
    y: (f64, f64),
    doors: &[(f64, f64)],
) -> Vec<Outline> {
    let mut cuts = vec![x0];
    for &(a, b) in doors {
        cuts.push(a);
        cuts.push(b);
    }
    cuts.push(x1);
    assert_eq!(cuts.len() / 2, tags.len(), "one tag per wall segment");
    cuts.chunks(2)
        .zip(tags)
        .map(|(c, &tag)| wall(layer, tag, rect(c[0], c[1], y.0, y.1)))
        .collect()
}

fn walls() -> Vec<Outline> {
    let mut v = vec![
        // Outer shell. South and north walls run over the corners.
        wall("WALL-OUTER-S", "S-west", rect(0.0, 12000.0, 0.0, OUTER)),
        wall("WALL-OUTER-S", "S-mid", rect(12000.0, 16500.0, 0.0, OUTER)),
        wall("WALL-OUTER-S", "S-east", rect(17500.0, W, 0.0, OUTER)),
        wall("WALL-OUTER-E", "E-south", rect(W - OUTER, W, OUTER, 6500.0)),
        wall(
            "WALL-OUTER-E",
            "E-north",
            rect(W - OUTER, W, 7500.0, H - OUTER),
        ),
        wall("WALL-OUTER-N", "N-west", rect(0.0, 5000.0, H - OUTER, H)),
        wall("WALL-OUTER-N", "N-mid", rect(6000.0, 14000.0, H - OUTER, H)),
        wall("WALL-OUTER-N", "N-east", rect(14000.0, W, H - OUTER, H)),
        wall("WALL-OUTER-W", "W-south", rect(0.0, OUTER, OUTER, 6400.0)),
        wall(
            "WALL-OUTER-W",
            "W-north",
            rect(0.0, OUTER, 7600.0, H - OUTER),
        ),
    ];
    // Corridor walls, between the inner faces of the east and west walls.
    let doors_s = [
        (2500.0, 3500.0),
        (8500.0, 9500.0),
        (14500.0, 15500.0),
        (20500.0, 21500.0),
    ];
    let tags_s = ["CS1", "CS2", "CS3", "CS4", "CS5"];
    v.extend(run_x(
        "WALL-CORRIDOR-S",
        &tags_s,
        OUTER,
        W - OUTER,
        CS,
        &doors_s,
    ));
    let doors_n = [(3500.0, 4500.0), (11500.0, 12500.0), (18500.0, 19500.0)];
    let tags_n = ["CN1", "CN2", "CN3", "CN4"];
    v.extend(run_x(
        "WALL-CORRIDOR-N",
        &tags_n,
        OUTER,
        W - OUTER,
        CN,
        &doors_n,
    ));
    // Partitions, from the outer wall to the corridor wall.
    let hp = PARTITION / 2.0;
    for (tag, x) in [("PS1", 6000.0), ("PS2", 12000.0), ("PS3", 18000.0)] {
        v.push(wall(
            "WALL-PARTITION-S",
            tag,
            rect(x - hp, x + hp, OUTER, CS.0),
        ));
    }
    for (tag, x) in [("PN1", 8000.0), ("PN2", 16000.0)] {
        v.push(wall(
            "WALL-PARTITION-N",
            tag,
            rect(x - hp, x + hp, CN.1, H - OUTER),
        ));
    }
    v
}

fn door_leaves() -> Vec<Note> {
    // One open leaf (a line at right angles to the wall) at the first jamb of each door.
    let mut v = Vec::new();
    for x in [2500.0, 8500.0, 14500.0, 20500.0] {
        v.push(Note::Line("A-DOOR", [x, CS.0], [x, CS.0 - 900.0]));
    }
    for x in [3500.0, 11500.0, 18500.0] {
        v.push(Note::Line("A-DOOR", [x, CN.1], [x, CN.1 + 900.0]));
    }
    v.push(Note::Line(
        "A-DOOR",
        [16500.0, OUTER],
        [16500.0, OUTER + 900.0],
    ));
    v.push(Note::Line(
        "A-DOOR",
        [5000.0, H - OUTER],
        [5000.0, H - OUTER - 900.0],
    ));
    v.push(Note::Line(
        "A-DOOR",
        [OUTER, 6400.0],
        [OUTER + 1100.0, 6400.0],
    ));
    v.push(Note::Line(
        "A-DOOR",
        [W - OUTER, 6500.0],
        [W - OUTER - 900.0, 6500.0],
    ));
    v
}

fn grid() -> Vec<Note> {
    let mut v = Vec::new();
    for x in [0.0, 6000.0, 12000.0, 18000.0, W] {
        v.push(Note::Line("ANNO-GRID", [x, -1000.0], [x, H + 1000.0]));
    }
    for y in [0.0, 7000.0, H] {
        v.push(Note::Line("ANNO-GRID", [-1000.0, y], [W + 1000.0, y]));
    }
    v
}

/// The site definition.
pub fn site() -> Site {
    let col = |x: f64| {
        wall(
            "COLUMNS",
            "column",
            rect(x - 150.0, x + 150.0, 6850.0, 7150.0),
        )
    };
    let (s, e, n) = (-FRAC_PI_2, 0.0, FRAC_PI_2);
    let stations = vec![
        marker("S1", 4500.0, 1800.0, s),
        marker("S2", 15000.0, 1800.0, s),
        marker("S3", 21500.0, 3500.0, e),
        marker("S4", 17500.0, 11500.0, n),
        marker("S5", 7000.0, 11500.0, n),
        marker("S6", 2000.0, 10500.0, PI),
        marker("S7", 7500.0, 6600.0, s),
        marker("S8", 17000.0, 6600.0, s),
        marker("S9", 10000.0, 7500.0, n),
        marker("S10", 9000.0, 3000.0, e),
        marker("S11", 12000.0, 11000.0, PI),
    ];
    let task = |id, build, note| Task {
        id,
        at: At::Station(id),
        build,
        note,
    };
    use Build::{Layer, Wall};
    let mut notes = vec![Note::Outline(
        "SITE-BOUNDARY",
        rect(-3000.0, W + 3000.0, -3000.0, H + 3000.0),
    )];
    notes.extend(grid());
    notes.extend(door_leaves());
    Site {
        name: "demo-floor",
        about: &[
            "plansight task file: the demo floor. One storey of a 24 x 14 m masonry building under",
            "construction (mm): 240 mm outer walls in ten sections, a corridor between 175 mm walls,",
            "115 mm partitions, three columns, an existing stair core, seven reflector columns",
            "(four outside, three in the corridor) and eleven stations. The shell goes up first,",
            "section by section, then the corridor walls, then the partitions; the later room",
            "stations see almost no reflector and localize on the walls built so far.",
            "Some tasks name whole layers, others single walls by DXF handle.",
        ],
        layers: vec![
            ("WALL-OUTER-S", 1),
            ("WALL-OUTER-E", 1),
            ("WALL-OUTER-N", 1),
            ("WALL-OUTER-W", 1),
            ("WALL-CORRIDOR-S", 30),
            ("WALL-CORRIDOR-N", 30),
            ("WALL-PARTITION-S", 6),
            ("WALL-PARTITION-N", 6),
            ("COLUMNS", 8),
            ("FIXED-EXISTING", 9),
            ("REFLECTORS", 4),
            ("STATIONS", 3),
            ("A-DOOR", 2),
            ("ANNO-GRID", 8),
            ("SITE-BOUNDARY", 8),
        ],
        walls: walls(),
        fixed: vec![
            col(6000.0),
            col(12000.0),
            col(18000.0),
            wall(
                "FIXED-EXISTING",
                "stair core",
                rect(19000.0, 22000.0, 10500.0, 13000.0),
            ),
        ],
        reflector_diameter: 100.0,
        reflectors: vec![
            marker("R1", -1500.0, -1500.0, 0.0),
            marker("R2", W + 1500.0, -1500.0, 0.0),
            marker("R3", W + 1500.0, H + 1500.0, 0.0),
            marker("R4", -1500.0, H + 1500.0, 0.0),
            marker("R5", 2000.0, 7000.0, 0.0),
            marker("R6", 22000.0, 7000.0, 0.0),
            marker("R7", 15000.0, 7700.0, 0.0),
        ],
        stations,
        glyph_mm: 600.0,
        notes,
        tasks: vec![
            task(
                "S1",
                vec![Wall("S-west")],
                "S1: open site, every reflector visible. Builds the south wall, west section.",
            ),
            task(
                "S2",
                vec![Wall("S-mid"), Wall("S-east")],
                "S2: builds the rest of the south wall, either side of the south door.",
            ),
            task(
                "S3",
                vec![Layer("WALL-OUTER-E")],
                "S3: builds the whole east wall (both sections, by layer).",
            ),
            task(
                "S4",
                vec![Wall("N-east")],
                "S4: builds the north wall, east section.",
            ),
            task(
                "S5",
                vec![Wall("N-west"), Wall("N-mid")],
                "S5: builds the rest of the north wall, either side of the north door.",
            ),
            task(
                "S6",
                vec![Layer("WALL-OUTER-W")],
                "S6: closes the shell with the west wall (by layer).",
            ),
            task(
                "S7",
                vec![Wall("CS1"), Wall("CS2"), Wall("CS3")],
                "S7: shell complete; corridor reflectors only. Builds the south corridor wall, west part.",
            ),
            task(
                "S8",
                vec![Wall("CS4"), Wall("CS5")],
                "S8: builds the south corridor wall, east part.",
            ),
            task(
                "S9",
                vec![Layer("WALL-CORRIDOR-N")],
                "S9: builds the north corridor wall (by layer).",
            ),
            task(
                "S10",
                vec![Layer("WALL-PARTITION-S")],
                "S10: in a closed south room; walls carry the localization. Builds the south partitions.",
            ),
            task(
                "S11",
                vec![Layer("WALL-PARTITION-N")],
                "S11: in a north room; builds the north partitions.",
            ),
            Task {
                id: "final",
                at: At::Pose([14000.0, 7000.0], 0.0),
                build: vec![],
                note: "final: check pose in the corridor (not a drawing station); builds nothing.",
            },
        ],
        lidar: vec![
            (
                "angular_resolution_deg",
                "0.1".into(),
                "a 0.1° navigation lidar: 100 mm reflectors stay resolvable to ~19 m",
            ),
            ("first_beam_deg", "-180.0".into(), "default"),
            ("fov_deg", "360.0".into(), "default"),
            ("max_range_m", "30.0".into(), "default"),
        ],
        tolerance: (10.0, 0.5),
        wall_mm: Some((
            10.0,
            "a wall may stand this far off its drawn line (1σ); 0: exactly as drawn",
        )),
        explicit_layers: false,
    }
}
