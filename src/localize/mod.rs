//! `localize`: pose estimation from reflectors, from walls, and their fusion.

pub mod fusion;
pub mod icp;
