//! `visibility`: from the scene at task k, predict what the lidar sees at a pose.
