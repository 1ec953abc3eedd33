//! DXF file → [`SitePlan`].
//!
//! # Units
//! Input coordinates are in drawing units (`$INSUNITS`, or
//! [`ImportOptions::units_override`]); everything produced is metres and
//! radians. Arcs and bulges become polylines with ≤ 1 mm chord error (in metres,
//! after scaling).
//!
//! # What is accepted
//! A file must be a complete drawing: not empty, with an ENTITIES section and
//! the closing `0/EOF` (checked on the raw bytes, because the reader accepts a
//! truncated file and drops what is missing). An empty ENTITIES section is a
//! valid drawing and loads with no entities; deciding that a plan without
//! reflectors is useless is the task file's job, not the importer's.
//! Only modelspace is read. INSERTs are expanded recursively (depth ≤ 16,
//! cycles refused); entities on layer `0` inside a block take the INSERT's layer.

mod convert;
mod insert;
mod names;
mod raw_scan;
mod repair;
mod report;
mod shapes;
mod source;
mod warn;
mod xform;

pub use report::{InspectIds, InspectReport};
pub(crate) use source::catch_reader_panic;

use super::{LayerInfo, LayerRoles, PlanError, Role, SitePlan, Units};
use convert::{Converter, Frame};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How to read a drawing.
#[derive(Clone, Debug, Default)]
pub struct ImportOptions {
    /// Units to use instead of `$INSUNITS` (several real drawings lie about theirs).
    pub units_override: Option<Units>,
    /// Layer → role patterns.
    pub roles: LayerRoles,
}

/// Reads a drawing for `plansight inspect`: the [`SitePlan`] summarised.
pub fn inspect(path: &Path, opts: &ImportOptions) -> Result<InspectReport, PlanError> {
    Ok(InspectReport::from_plan(&load(path.to_path_buf(), opts)?))
}

pub(super) fn load(path: PathBuf, opts: &ImportOptions) -> Result<SitePlan, PlanError> {
    let bytes = source::read_limited(&path)?;
    from_bytes(path, &bytes, opts)
}

/// The import proper, on the whole file in memory; `path` names the drawing
/// in errors and in [`SitePlan::path`].
pub(super) fn from_bytes(
    path: PathBuf,
    bytes: &[u8],
    opts: &ImportOptions,
) -> Result<SitePlan, PlanError> {
    source::check_size(&path, bytes.len() as u64)?;
    let raw = source::check_structure(&path, bytes)?;
    let mut warnings = Vec::new();
    let drawing = match source::parse(&path, bytes) {
        Ok(d) => d,
        Err(first) => retry(&path, bytes, raw.ascii.is_some(), first, &mut warnings)?,
    };

    let (units, scale_to_m) = units_of(&drawing, opts, &mut warnings);
    let version = if raw.has_version {
        names::version_name(drawing.header.version)
    } else {
        "unknown".to_string()
    };

    let mut conv = Converter::new(&drawing, raw.ascii.as_ref(), &opts.roles);
    let all: Vec<&dxf::entities::Entity> = drawing.entities().collect();
    let ids = convert::entity_ids(&all, raw.ascii.as_ref().map(|a| a.entities.as_slice()));
    let root = Frame::root(scale_to_m);
    let mut read_counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut layers: BTreeMap<String, usize> = BTreeMap::new();
    let modelspace = all
        .iter()
        .zip(&ids)
        .filter(|(e, _)| !e.common.is_in_paper_space);
    for (e, id) in modelspace {
        *read_counts
            .entry(names::type_name(&e.specific).to_string())
            .or_default() += 1;
        *layers.entry(e.common.layer.clone()).or_default() += 1;
        conv.visit(e, id, &root);
    }
    let entity_counts = merge_counts(&read_counts, raw.ascii.as_ref(), &mut warnings);
    if let Some(a) = raw.ascii.as_ref() {
        warnings.extend(dropped_on_roles(a, &read_counts, &opts.roles));
    }
    warnings.extend(conv.warnings.into_sentences());
    let out = conv.out;

    let mut plan = SitePlan {
        path,
        version,
        units,
        units_overridden: opts.units_override.is_some(),
        scale_to_m,
        extents: out.extents,
        walls: out.walls,
        reflectors: out.reflectors,
        stations: out.stations,
        fixed: out.fixed,
        layers: layer_infos(layers, &opts.roles),
        entity_counts,
        warnings,
        survey: Vec::new(),
    };
    // `inspect` shows it; a task file refuses such a plan (sequence::Project).
    if let Some(w) = plan.units_implausible() {
        plan.warnings.push(w);
    }
    if let Some(w) = plan.extents_implausible() {
        plan.warnings.push(w);
    }
    Ok(plan)
}

/// Second attempt for ASCII files the reader rejected over parts plansight does
/// not use. A corrupt header date stays an error; a date the reader cannot
/// place in the local time zone (`TZ`) is dropped.
fn retry(
    path: &Path,
    bytes: &[u8],
    ascii: bool,
    first: PlanError,
    warnings: &mut Vec<String>,
) -> Result<dxf::Drawing, PlanError> {
    let tz_panic = matches!(&first, PlanError::ReaderPanicked { message, .. }
        if message.contains("Ambiguous local time"));
    let (fixed, note) = match (ascii, tz_panic) {
        (false, _) => return Err(first),
        (true, true) => (
            repair::strip_dates(bytes).map(|b| repair::repair_ascii(&b).unwrap_or(b)),
            "The DXF reader cannot read the drawing's dates in this time zone; they and the OBJECTS section were ignored (set TZ=UTC to avoid this).",
        ),
        (true, false) => (
            repair::repair_ascii(bytes),
            "The DXF reader rejected the file as written; it was read after dropping extended data (XDATA) and stray LWPOLYLINE width codes.",
        ),
    };
    let Some(fixed) = fixed else {
        return Err(first);
    };
    let d = source::parse(path, &fixed).map_err(|_| first)?;
    warnings.push(note.to_string());
    Ok(d)
}

/// Units from the override or `$INSUNITS`; units no site uses read as unitless.
fn units_of(d: &dxf::Drawing, opts: &ImportOptions, warnings: &mut Vec<String>) -> (Units, f64) {
    if let Some(u) = opts.units_override {
        return (u, u.scale_to_m());
    }
    let code = d.header.default_drawing_units as i32;
    let units = Units::from_insunits(code).unwrap_or_else(|| {
        warnings.push(format!(
            "$INSUNITS {code} ({:?}) is not a site unit; coordinates are read as unitless (metres). Set the units in the task file.",
            d.header.default_drawing_units
        ));
        Units::Unitless
    });
    (units, units.scale_to_m())
}

/// Counts for the report: the reader's for the geometry types (that is what was
/// converted), the raw ENTITIES scan's for the rest, which the reader partly drops.
fn merge_counts(
    read: &BTreeMap<String, usize>,
    scan: Option<&raw_scan::AsciiScan>,
    warnings: &mut Vec<String>,
) -> BTreeMap<String, usize> {
    let Some(scan) = scan else {
        return read.clone();
    };
    let raw = scan.modelspace_counts();
    let mut merged = raw.clone();
    for (name, &n_raw) in &raw {
        let n_read = read.get(name).copied().unwrap_or(0);
        if n_read < n_raw {
            let mut layers: Vec<&str> = scan
                .entities
                .iter()
                .filter(|e| !e.paper && &e.kind == name)
                .map(|e| e.layer.as_deref().unwrap_or("0"))
                .collect();
            layers.sort_unstable();
            layers.dedup();
            let shown: Vec<String> = layers.iter().take(5).map(|l| format!("`{l}`")).collect();
            let more = match layers.len().saturating_sub(5) {
                0 => String::new(),
                n => format!(" and {n} more"),
            };
            warnings.push(format!(
                "The DXF reader read {n_read} of the {n_raw} {name} entities in modelspace; the others are not used (on layers {}{more}).",
                shown.join(", ")
            ));
        }
    }
    for name in names::GEOMETRY_TYPES {
        match read.get(name) {
            Some(&n) => merged.insert(name.to_string(), n),
            None => merged.remove(name),
        };
    }
    for (name, &n) in read {
        merged.entry(name.clone()).or_insert(n);
    }
    merged
}

/// One sentence per entity type the reader dropped (HATCH above all) that
/// stands on wall or fixed layers: a hatch fills a wall, and the wall is only
/// in the model if its faces are also drawn as lines or an outline.
fn dropped_on_roles(
    raw: &raw_scan::AsciiScan,
    read: &BTreeMap<String, usize>,
    roles: &LayerRoles,
) -> Vec<String> {
    let raw_counts = raw.modelspace_counts();
    let mut by_kind: BTreeMap<&str, BTreeMap<&str, usize>> = BTreeMap::new();
    for e in raw.entities.iter().filter(|e| !e.paper) {
        let dropped = read.get(&e.kind).copied().unwrap_or(0) < raw_counts[&e.kind];
        let layer = e.layer.as_deref().unwrap_or("0");
        if dropped && matches!(roles.role_of(layer), Some(Role::Wall | Role::Fixed)) {
            *by_kind
                .entry(e.kind.as_str())
                .or_default()
                .entry(layer)
                .or_default() += 1;
        }
    }
    by_kind
        .into_iter()
        .map(|(kind, layers)| {
            let n: usize = layers.values().sum();
            let names: Vec<String> = layers.keys().map(|l| format!("`{l}`")).collect();
            format!(
                "{n} {kind} entities on wall or fixed layers ({}) are ignored: plansight takes a wall from the lines, polylines, arcs and circles of its faces, never from a fill; a wall drawn only as a {kind} is missing from the model.",
                names.join(", ")
            )
        })
        .collect()
}

fn layer_infos(layers: BTreeMap<String, usize>, roles: &LayerRoles) -> Vec<LayerInfo> {
    layers
        .into_iter()
        .map(|(name, entities)| LayerInfo {
            role: roles.role_of(&name),
            name,
            entities,
        })
        .collect()
}

/// Lower-case role name used as a report key.
fn role_key(r: Role) -> &'static str {
    match r {
        Role::Wall => "wall",
        Role::Reflector => "reflector",
        Role::Station => "station",
        Role::Fixed => "fixed",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An entities-only ASCII DXF in metres: `body` is code/value lines.
    fn drawing(body: &str) -> Vec<u8> {
        format!(
            "0\nSECTION\n2\nHEADER\n9\n$INSUNITS\n70\n6\n0\nENDSEC\n0\nSECTION\n2\nENTITIES\n{body}0\nENDSEC\n0\nEOF\n"
        )
        .into_bytes()
    }

    fn load(bytes: &[u8]) -> SitePlan {
        from_bytes("t.dxf".into(), bytes, &ImportOptions::default()).unwrap()
    }

    const LINE: &str = "0\nLINE\n5\n10\n8\nA-WALL\n10\n0.0\n20\n0.0\n11\n5.0\n21\n0.0\n";

    #[test]
    fn wall_polyline_width_is_named_as_ignored() {
        let lw = "0\nLWPOLYLINE\n5\n11\n100\nAcDbEntity\n8\nA-WALL\n100\nAcDbPolyline\n90\n2\n70\n0\n43\n0.24\n10\n0.0\n20\n3.0\n10\n5.0\n20\n3.0\n";
        let plan = load(&drawing(&format!("{LINE}{lw}")));
        assert_eq!(plan.walls.len(), 2);
        assert!(
            plan.warnings
                .iter()
                .any(|w| w.contains("LWPOLYLINE 11") && w.contains("width (0.24")),
            "{:?}",
            plan.warnings
        );
        // The same polyline on a layer without a role says nothing.
        let plan = load(&drawing(&format!(
            "{LINE}{}",
            lw.replace("A-WALL", "A-NOTE")
        )));
        assert!(
            !plan.warnings.iter().any(|w| w.contains("width")),
            "{:?}",
            plan.warnings
        );
    }

    #[test]
    fn hatch_on_a_wall_layer_is_named_as_ignored() {
        let hatch = "0\nHATCH\n5\n12\n8\nA-WALL\n0\nHATCH\n5\n13\n8\nA-HATCH\n";
        let plan = load(&drawing(&format!("{LINE}{hatch}")));
        let w: Vec<&String> = plan
            .warnings
            .iter()
            .filter(|w| w.contains("wall or fixed layers"))
            .collect();
        assert_eq!(w.len(), 1, "{:?}", plan.warnings);
        assert!(
            w[0].starts_with("1 HATCH") && w[0].contains("`A-WALL`"),
            "{}",
            w[0]
        );
    }

    #[test]
    fn absurd_extents_are_warned_naming_the_units() {
        let plan = load(&drawing(LINE));
        assert_eq!(plan.extents_implausible(), None);
        let opts = ImportOptions {
            units_override: Some(Units::Mm),
            ..ImportOptions::default()
        };
        let plan = from_bytes("t.dxf".into(), &drawing(LINE), &opts).unwrap();
        let w = plan
            .warnings
            .iter()
            .find(|w| w.contains("too small for a site"));
        assert!(
            w.is_some_and(|w| w.contains("read as mm (from the task file)")),
            "{:?}",
            plan.warnings
        );
        let far = LINE.replace("5.0\n21", "20000.0\n21");
        let plan = load(&drawing(&far));
        assert!(
            plan.warnings
                .iter()
                .any(|w| w.contains("too large for a site")),
            "{:?}",
            plan.warnings
        );
    }
}
