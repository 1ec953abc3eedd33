//! DXF names: entity type names and version names.

use dxf::entities::EntityType;
use dxf::enums::AcadVersion;

/// The DXF type name (group code 0) of an entity as the crate read it.
pub(super) fn type_name(t: &EntityType) -> &'static str {
    use EntityType as E;
    match t {
        E::Face3D(_) => "3DFACE",
        E::Solid3D(_) => "3DSOLID",
        E::ProxyEntity(_) => "ACAD_PROXY_ENTITY",
        E::Arc(_) => "ARC",
        E::ArcAlignedText(_) => "ARCALIGNEDTEXT",
        E::AttributeDefinition(_) => "ATTDEF",
        E::Attribute(_) => "ATTRIB",
        E::Body(_) => "BODY",
        E::Circle(_) => "CIRCLE",
        E::RotatedDimension(_)
        | E::RadialDimension(_)
        | E::DiameterDimension(_)
        | E::AngularThreePointDimension(_)
        | E::OrdinateDimension(_) => "DIMENSION",
        E::Ellipse(_) => "ELLIPSE",
        E::Helix(_) => "HELIX",
        E::Image(_) => "IMAGE",
        E::Insert(_) => "INSERT",
        E::Leader(_) => "LEADER",
        E::Light(_) => "LIGHT",
        E::Line(_) => "LINE",
        E::LwPolyline(_) => "LWPOLYLINE",
        E::MLine(_) => "MLINE",
        E::MText(_) => "MTEXT",
        E::OleFrame(_) => "OLEFRAME",
        E::Ole2Frame(_) => "OLE2FRAME",
        E::ModelPoint(_) => "POINT",
        E::Polyline(_) => "POLYLINE",
        E::Ray(_) => "RAY",
        E::Region(_) => "REGION",
        E::RText(_) => "RTEXT",
        E::Section(_) => "SECTION",
        E::Seqend(_) => "SEQEND",
        E::Shape(_) => "SHAPE",
        E::Solid(_) => "SOLID",
        E::Spline(_) => "SPLINE",
        E::Text(_) => "TEXT",
        E::Tolerance(_) => "TOLERANCE",
        E::Trace(_) => "TRACE",
        E::DgnUnderlay(_) => "DGNUNDERLAY",
        E::DwfUnderlay(_) => "DWFUNDERLAY",
        E::PdfUnderlay(_) => "PDFUNDERLAY",
        E::Vertex(_) => "VERTEX",
        E::Wipeout(_) => "WIPEOUT",
        E::XLine(_) => "XLINE",
    }
}

/// The types plansight turns into geometry; their counts come from the reader.
pub(super) const GEOMETRY_TYPES: [&str; 7] = [
    "LINE",
    "LWPOLYLINE",
    "POLYLINE",
    "ARC",
    "CIRCLE",
    "INSERT",
    "POINT",
];

/// `R2018 (AC1032)` style name of a version.
pub(super) fn version_name(v: AcadVersion) -> String {
    use AcadVersion as V;
    let (name, code) = match v {
        V::R10 => ("R10", "AC1006"),
        V::R11 | V::R12 => ("R12", "AC1009"),
        V::R13 => ("R13", "AC1012"),
        V::R14 => ("R14", "AC1014"),
        V::R2000 => ("R2000", "AC1015"),
        V::R2004 => ("R2004", "AC1018"),
        V::R2007 => ("R2007", "AC1021"),
        V::R2010 => ("R2010", "AC1024"),
        V::R2013 => ("R2013", "AC1027"),
        V::R2018 => ("R2018", "AC1032"),
        other => return format!("{other:?}"),
    };
    format!("{name} ({code})")
}
