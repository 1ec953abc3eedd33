//! Scan registration: the paper's point-to-point ICP family and plansight's
//! model-aided point-to-line Gb-ICP against the drawing.

mod clouds;
mod crlb;
mod grid;
mod model;
mod point_to_line;
mod point_to_point;
mod register_clouds;

pub use clouds::{
    CloudFileError, parse_cloud_csv, parse_segments_csv, read_cloud_csv, read_segments_csv,
};
pub use crlb::{wall_crlb, wall_fisher_information};
pub(crate) use grid::{ENDS_KNOWN, JOINT_MARGIN_SIGMAS, MEET_M};
pub use grid::{ModelSegment, SegmentGrid};
pub use model::{
    FaceKey, LabelTolerance, ModelCells, ModelOwner, WallModel, building_points, locate_on_walls,
};
pub use point_to_line::{
    Degeneracy, IcpError, OwnerResidual, PointToLineParams, Registration, register_points_to_lines,
};
pub(crate) use point_to_line::{covariance_and_degeneracy, pseudo_inverse, scan_tangents};
pub use point_to_point::{
    NeighbourSearch, PointIcpError, PointRegistration, PointToPointParams,
    register_points_to_points,
};
pub use register_clouds::{
    CloudMethod, CloudRegistration, CloudRegistrationError, CloudRegistrationReport, InitPose,
    register_cloud_files,
};
