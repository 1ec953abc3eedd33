//! Every real drawing in `../shared/realdata/dxf/` loads, and the reader's
//! geometry-type counts equal ezdxf's (`reference_counts.json`).

use plansight::plan::{ImportOptions, Role, SitePlan, Units, inspect};
use std::path::{Path, PathBuf};

const GEOMETRY_TYPES: [&str; 7] = [
    "LINE",
    "LWPOLYLINE",
    "POLYLINE",
    "ARC",
    "CIRCLE",
    "INSERT",
    "POINT",
];

mod common;

/// The drawings' folder (`dxf/` of the real data, with its
/// `reference_counts.json`); a skip, or a failure under `PLANSIGHT_STRICT=1`.
fn realdata() -> Option<PathBuf> {
    common::realdata("dxf/reference_counts.json").map(|p| p.parent().unwrap().to_path_buf())
}

fn reference(dir: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("reference_counts.json")).unwrap();
    serde_json::from_str::<Vec<serde_json::Value>>(&text).unwrap()
}

#[test]
fn every_real_drawing_loads_with_reference_counts() {
    let Some(dir) = realdata() else { return };
    let refs = reference(&dir);
    // MANIFEST §1: 18 drawings and 5 odd files; a file it lists and the
    // folder lacks fails below (inspect cannot read it).
    assert_eq!(
        refs.len(),
        23,
        "reference_counts.json lists {} files",
        refs.len()
    );
    let mut failures = Vec::new();
    for r in &refs {
        let rel = r["file"].as_str().unwrap();
        let path = dir.join(rel.trim_start_matches("dxf/"));
        let report = match inspect(&path, &ImportOptions::default()) {
            Ok(rep) => rep,
            Err(e) => {
                failures.push(format!("{rel}: {e}"));
                continue;
            }
        };
        for t in GEOMETRY_TYPES {
            let want = r["msp_counts"].get(t).and_then(|v| v.as_u64()).unwrap_or(0) as usize;
            let got = report.entities.get(t).copied().unwrap_or(0);
            if want != got {
                failures.push(format!("{rel}: {t} read {got}, ezdxf says {want}"));
            }
        }
        if let Some(e) = &report.extents {
            assert!(
                e.min.x.is_finite() && e.max.y.is_finite(),
                "{rel}: extents {e:?}"
            );
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn odd_files_behave() {
    let Some(dir) = realdata() else { return };
    let opts = ImportOptions::default();
    let minimal = inspect(
        &dir.join("odd/ezdxf_Minimal_DXF_AC1009_entities_only.dxf"),
        &opts,
    )
    .unwrap();
    assert!(minimal.entities.is_empty());
    assert_eq!(minimal.version, "unknown");
    assert!(minimal.extents.is_none());

    let trash = SitePlan::load(dir.join("odd/ezdxf_R12_with_trash_beyond_EOF.dxf"), &opts).unwrap();
    assert_eq!(trash.entity_counts.get("CIRCLE"), Some(&1));
    let e = trash.extents;
    assert!(
        (e.min.x + 1.5).abs() < 1e-9 && (e.max.y - 1.5).abs() < 1e-9,
        "{e:?}"
    );
}

#[test]
fn inch_drawing_with_wrong_insunits_reads_right_with_override() {
    let Some(dir) = realdata() else { return };
    let path = dir.join("bjnortier_floorplan_AC1018.dxf");
    let opts = ImportOptions {
        units_override: Some(Units::In),
        ..ImportOptions::default()
    };
    let plan = SitePlan::load(&path, &opts).unwrap();
    assert!(plan.units_overridden);
    assert_eq!(plan.version, "R2004 (AC1018)");
    // The span of the modelspace LINE/LWPOLYLINE coordinates in the raw file is
    // x -684.062..182.090, y -220.633..351.367 (inches; ezdxf's larger box also
    // counts text, dimensions and hatches, which plansight does not read).
    let e = plan.extents;
    let inch = 0.0254;
    assert!((e.min.x - -684.0621484 * inch).abs() < 1e-6, "{e:?}");
    assert!((e.max.x - 182.0902808 * inch).abs() < 1e-6, "{e:?}");
    assert!((e.min.y - -220.6328682 * inch).abs() < 1e-6, "{e:?}");
    assert!((e.max.y - 351.3671318 * inch).abs() < 1e-6, "{e:?}");
    let size = e.size();
    assert!(
        (size.x - 22.0).abs() < 0.01 && (size.y - 14.53).abs() < 0.01,
        "{size:?}"
    );

    let xref_walls = plan
        .walls
        .iter()
        .filter(|w| w.source.layer == "xref-Bishop-Overland-08$0$A-WALL")
        .count();
    assert!(
        xref_walls > 100,
        "{xref_walls} walls on the xref wall layer"
    );
    let layer = plan
        .layers
        .iter()
        .find(|l| l.name == "xref-Bishop-Overland-08$0$A-WALL")
        .unwrap();
    assert_eq!(layer.role, Some(Role::Wall));
    assert_eq!(layer.entities, 177);

    let as_mm = SitePlan::load(&path, &ImportOptions::default()).unwrap();
    assert_eq!(as_mm.units, Units::Mm);
    assert!(as_mm.extents.size().x < 1.0);
}
