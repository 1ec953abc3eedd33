//! [`SitePlan`](super::SitePlan)-style items → a DXF drawing (R2018, `$INSUNITS`). (Being written.)

/// Builds a DXF drawing entity by entity.
pub struct PlanWriter;

/// One item to write.
pub enum WriteEntity {}
