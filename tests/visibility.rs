//! Known-answer tests of the ray caster and the visibility prediction, on
//! scenes built in code. One binary; the modules split it by concern.

#[path = "visibility/caster.rs"]
mod caster; // ray casting
#[path = "visibility/common.rs"]
mod common; // scene builders
#[path = "visibility/masked.rs"]
mod masked;
#[path = "visibility/reflectors.rs"]
mod reflectors; // reflector states
#[path = "visibility/surfaces.rs"]
mod surfaces; // walls, condition, report // one caster for a build sequence, walls masked by build step
