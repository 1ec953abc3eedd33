//! `/drawing` as a stream of changes: each message carries only the entities
//! that changed since the one before, by id (Foxglove keeps a `SceneEntity`
//! until an entity with the same id replaces it or a deletion removes it), so
//! a run's MCAP grows with the changes of the build, not with stations ×
//! walls.
//!
//! Entities (all in frame `map`):
//!
//! | id | what | sent |
//! |---|---|---|
//! | `wall/<id>` | one per drawn wall, coloured by its state; metadata `state` = `standing`, `being-built`, `not-yet-built` or `off-plan` | in a snapshot; when its state changes |
//! | `fixed` | the fixed structures | in a snapshot |
//! | `reflector/<id>` | one per reflector, coloured used / predicted / hidden at the station; metadata `look` | in a snapshot; when its colour changes |
//! | `stations` | every task's planned pose (grey arrows) | in a snapshot |
//! | `stations/current` | the current task's (green, drawn above) | when the task changes; deleted after the last |
//! | `walls/measured` | the walls the station measured, at their measured pose | per station that measured walls; deleted at the next that did not |
//! | `walls/as-built`, `walls/as-built-beyond` | the walls as built, within and beyond the tolerance | with the finished site |
//!
//! A *snapshot* starts with a deletion of every entity and holds the whole
//! state: the first message, the finished site, one when a late client
//! subscribes to the live view, and one whenever the changes since the last
//! snapshot add up to as many primitives as a snapshot holds (so snapshots
//! at most double the changes, and a viewer that starts from any snapshot
//! applies a bounded number of changes after it).

use super::{
    AS_BUILT, AS_BUILT_BEYOND, BUILDING, FIXED, HIDDEN, NOT_YET, OFF_PLAN, PLANNED, PREDICTED,
    REFLECTOR_HEIGHT_M, STANDING, STATION, USED, entity, lines_entity, pose, segments, v3, yaw,
};
use crate::geom::PoseXYT;
use crate::pipeline::StationRecord;
use crate::plan::Geometry;
use crate::sequence::Project;
use crate::verify::AsBuiltWall;
use foxglove::messages::{
    ArrowPrimitive, Color, CylinderPrimitive, KeyValuePair, Point3, Pose, SceneEntity,
    SceneEntityDeletion, SceneUpdate, Timestamp, scene_entity_deletion,
};
use std::collections::BTreeSet;

/// A wall's state while the robot localizes at a task.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum WallState {
    /// Built at an earlier task.
    Standing,
    /// Built at this task (after the robot localizes).
    BeingBuilt,
    /// Built at a later task, or never.
    NotYetBuilt,
    /// Left out as built off the drawing.
    OffPlan,
}

impl WallState {
    /// The name in the entity's `state` metadata.
    pub(crate) fn name(self) -> &'static str {
        match self {
            WallState::Standing => "standing",
            WallState::BeingBuilt => "being-built",
            WallState::NotYetBuilt => "not-yet-built",
            WallState::OffPlan => "off-plan",
        }
    }

    fn colour(self) -> Color {
        match self {
            WallState::Standing => STANDING,
            WallState::BeingBuilt => BUILDING,
            WallState::NotYetBuilt => NOT_YET,
            WallState::OffPlan => OFF_PLAN,
        }
    }
}

/// How a reflector is drawn at a station.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Look {
    /// In the estimate.
    Used,
    /// Predicted visible (or no station: the finished site).
    Predicted,
    /// Neither.
    Hidden,
}

impl Look {
    fn name(self) -> &'static str {
        match self {
            Look::Used => "used",
            Look::Predicted => "predicted",
            Look::Hidden => "hidden",
        }
    }

    fn colour(self) -> Color {
        match self {
            Look::Used => USED,
            Look::Predicted => PREDICTED,
            Look::Hidden => HIDDEN,
        }
    }
}

/// What the drawing shows at one moment.
pub(crate) struct DrawingAt<'a> {
    /// The task the robot localizes at (the number of tasks: the finished site).
    pub k: usize,
    /// Its record, when it is the station's verify (measured walls, reflector colours).
    pub record: Option<&'a StationRecord>,
    /// Walls left out as off the drawing.
    pub off_plan: &'a BTreeSet<&'a str>,
    /// The walls as built (the finished site).
    pub as_built: &'a [AsBuiltWall],
}

/// The `/drawing` state last sent, and what the next message must change.
pub(crate) struct DrawingStream {
    /// Per plan wall, the task that builds it first (`None`: never).
    built_at: Vec<Option<usize>>,
    /// Per plan wall, its state as last sent (empty until the first snapshot).
    walls: Vec<WallState>,
    /// Per reflector, its look as last sent.
    reflectors: Vec<Look>,
    /// The task `stations/current` shows, when shown.
    current: Option<usize>,
    /// `walls/measured` is shown.
    measured: bool,
    /// Primitives sent as changes since the last snapshot.
    changes: usize,
    /// The next message is a snapshot.
    snapshot_due: bool,
}

impl DrawingStream {
    /// A stream whose first message is a snapshot.
    pub(crate) fn new(project: &Project) -> DrawingStream {
        let mut built_at = vec![None; project.plan.walls.len()];
        for (k, t) in project.tasks.iter().enumerate() {
            for &i in &t.build {
                if let Some(b) = built_at.get_mut(i) {
                    b.get_or_insert(k);
                }
            }
        }
        DrawingStream {
            built_at,
            walls: Vec::new(),
            reflectors: Vec::new(),
            current: None,
            measured: false,
            changes: 0,
            snapshot_due: true,
        }
    }

    /// The next message will be a snapshot (e.g. a client subscribed late,
    /// or messages were not sent).
    pub(crate) fn resync(&mut self) {
        self.snapshot_due = true;
    }

    /// The message that brings a viewer from the state last sent to `at`:
    /// a snapshot when one is due (or `snapshot`), else the changes.
    pub(crate) fn update(
        &mut self,
        project: &Project,
        at: &DrawingAt,
        snapshot: bool,
        ts: Timestamp,
    ) -> SceneUpdate {
        let walls = self.wall_states(project, at);
        let reflectors = looks(project, at.record);
        let measured = measured_entity(project, at.record, ts);
        let current = (at.k < project.tasks.len()).then_some(at.k);
        let size = snapshot_size(project, at.record);
        let mut update = if snapshot || self.snapshot_due || self.changes >= size {
            self.changes = 0;
            self.snapshot_due = false;
            self.snapshot(project, &walls, &reflectors, measured, current, ts)
        } else {
            let (update, changed) =
                self.changes_to(project, &walls, &reflectors, measured, current, ts);
            self.changes += changed;
            update
        };
        if !at.as_built.is_empty() {
            (update.entities).extend(as_built_entities(project, at.as_built, ts));
        }
        self.walls = walls;
        self.reflectors = reflectors;
        update
    }

    /// Each plan wall's state at `at`.
    fn wall_states(&self, project: &Project, at: &DrawingAt) -> Vec<WallState> {
        let building: &[usize] = project.tasks.get(at.k).map_or(&[], |t| &t.build);
        (project.plan.walls.iter().zip(&self.built_at))
            .enumerate()
            .map(|(i, (w, built))| {
                if at.off_plan.contains(w.id.as_str()) {
                    WallState::OffPlan
                } else if built.is_some_and(|b| b < at.k) {
                    WallState::Standing
                } else if building.contains(&i) {
                    WallState::BeingBuilt
                } else {
                    WallState::NotYetBuilt
                }
            })
            .collect()
    }

    /// The whole state, after a deletion of every entity.
    #[allow(clippy::too_many_arguments)]
    fn snapshot(
        &mut self,
        project: &Project,
        walls: &[WallState],
        reflectors: &[Look],
        measured: Option<SceneEntity>,
        current: Option<usize>,
        ts: Timestamp,
    ) -> SceneUpdate {
        let plan = &project.plan;
        let mut entities: Vec<SceneEntity> = (0..plan.walls.len())
            .map(|i| wall_entity(project, i, walls[i], ts))
            .collect();
        let mut fixed = Vec::new();
        for f in &plan.fixed {
            segments(&f.geometry, &mut fixed);
        }
        entities.push(lines_entity("fixed", fixed, FIXED, ts));
        entities.extend(
            (0..plan.reflectors.len()).map(|i| reflector_entity(project, i, reflectors[i], ts)),
        );
        entities.push(stations_entity(project, ts));
        entities.extend(current.map(|k| current_entity(project, k, ts)));
        self.current = current;
        self.measured = measured.is_some();
        entities.extend(measured);
        SceneUpdate {
            deletions: vec![SceneEntityDeletion {
                timestamp: Some(ts),
                r#type: scene_entity_deletion::Type::All as i32,
                id: String::new(),
            }],
            entities,
        }
    }

    /// The entities that differ from the state last sent, and the deletions
    /// of those no longer shown; with the primitives it holds.
    fn changes_to(
        &mut self,
        project: &Project,
        walls: &[WallState],
        reflectors: &[Look],
        measured: Option<SceneEntity>,
        current: Option<usize>,
        ts: Timestamp,
    ) -> (SceneUpdate, usize) {
        let mut entities: Vec<SceneEntity> = (walls.iter().zip(&self.walls))
            .enumerate()
            .filter(|(_, (now, before))| now != before)
            .map(|(i, (now, _))| wall_entity(project, i, *now, ts))
            .collect();
        entities.extend(
            (reflectors.iter().zip(&self.reflectors))
                .enumerate()
                .filter(|(_, (now, before))| now != before)
                .map(|(i, (now, _))| reflector_entity(project, i, *now, ts)),
        );
        let mut deletions = Vec::new();
        if current != self.current {
            match current {
                Some(k) => entities.push(current_entity(project, k, ts)),
                None => deletions.push(deletion(CURRENT, ts)),
            }
            self.current = current;
        }
        // Changes counted as a snapshot counts them, the measured walls as one.
        let mut changed = entities.len() + deletions.len();
        match measured {
            Some(m) => {
                entities.push(m);
                self.measured = true;
                changed += 1;
            }
            None if self.measured => {
                deletions.push(deletion(MEASURED, ts));
                self.measured = false;
                changed += 1;
            }
            None => {}
        }
        let update = SceneUpdate {
            deletions,
            entities,
        };
        (update, changed)
    }
}

const CURRENT: &str = "stations/current";
const MEASURED: &str = "walls/measured";

/// The entity id of plan wall `id`.
pub(crate) fn wall_id(id: &str) -> String {
    format!("wall/{id}")
}

fn deletion(id: &str, ts: Timestamp) -> SceneEntityDeletion {
    SceneEntityDeletion {
        timestamp: Some(ts),
        r#type: scene_entity_deletion::Type::MatchingId as i32,
        id: id.into(),
    }
}

fn meta(key: &str, value: &str) -> KeyValuePair {
    KeyValuePair {
        key: key.into(),
        value: value.into(),
    }
}

/// Primitives in a snapshot: a line list per wall, the fixed structures, a
/// cylinder per reflector, an arrow per task, the current one and the
/// measured walls.
fn snapshot_size(project: &Project, record: Option<&StationRecord>) -> usize {
    let plan = &project.plan;
    let measured = record.is_some_and(|r| !r.walls_measured.is_empty());
    plan.walls.len() + 1 + plan.reflectors.len() + project.tasks.len() + 1 + usize::from(measured)
}

fn wall_entity(project: &Project, i: usize, state: WallState, ts: Timestamp) -> SceneEntity {
    let w = &project.plan.walls[i];
    let mut points = Vec::new();
    segments(&w.geometry, &mut points);
    SceneEntity {
        metadata: vec![meta("state", state.name())],
        ..lines_entity(&wall_id(&w.id), points, state.colour(), ts)
    }
}

fn reflector_entity(project: &Project, i: usize, look: Look, ts: Timestamp) -> SceneEntity {
    let rf = &project.plan.reflectors[i];
    SceneEntity {
        metadata: vec![meta("look", look.name())],
        cylinders: vec![CylinderPrimitive {
            pose: Some(Pose {
                position: Some(v3(rf.center.x, rf.center.y, REFLECTOR_HEIGHT_M / 2.0)),
                orientation: Some(yaw(0.0)),
            }),
            size: Some(v3(rf.diameter, rf.diameter, REFLECTOR_HEIGHT_M)),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(look.colour()),
        }],
        ..entity(&format!("reflector/{}", rf.id), ts)
    }
}

/// Each reflector's look at the station of `record` (none: the finished site).
fn looks(project: &Project, record: Option<&StationRecord>) -> Vec<Look> {
    (project.plan.reflectors.iter())
        .map(|rf| match record {
            Some(r) if r.reflectors_used.contains(&rf.id) => Look::Used,
            Some(r) if r.reflectors_predicted.contains(&rf.id) => Look::Predicted,
            Some(_) => Look::Hidden,
            None => Look::Predicted,
        })
        .collect()
}

/// The arrow of a planned pose, sized to the site.
fn arrow(project: &Project, p: &crate::geom::Pose, z: f64, colour: Color) -> ArrowPrimitive {
    let e = project.plan.extents.size();
    let size = (0.04 * e.x.max(e.y)).clamp(0.2, 2.0);
    ArrowPrimitive {
        pose: Some(pose(&PoseXYT::from(p), z)),
        shaft_length: size * 0.7,
        shaft_diameter: size * 0.08,
        head_length: size * 0.3,
        head_diameter: size * 0.2,
        color: Some(colour),
    }
}

fn stations_entity(project: &Project, ts: Timestamp) -> SceneEntity {
    SceneEntity {
        arrows: (project.tasks.iter())
            .map(|t| arrow(project, &t.planned, 0.05, STATION))
            .collect(),
        ..entity("stations", ts)
    }
}

/// Task `k`'s arrow, above the grey ones so that it hides its own.
fn current_entity(project: &Project, k: usize, ts: Timestamp) -> SceneEntity {
    SceneEntity {
        arrows: vec![arrow(project, &project.tasks[k].planned, 0.06, PLANNED)],
        metadata: vec![meta("task", &project.tasks[k].id)],
        ..entity(CURRENT, ts)
    }
}

/// The outline of wall or fixed structure `id` at measured offsets `m`.
fn outline(project: &Project, id: &str, m: &[f64; 4], out: &mut Vec<Point3>) {
    if let Some(g) = crate::report::as_built::geometry_of(project, id) {
        let closed = matches!(
            g,
            Geometry::Polyline { closed: true, .. } | Geometry::Circle { .. }
        );
        let points = crate::report::as_built::outline_at(g, m);
        segments(&Geometry::Polyline { points, closed }, out);
    }
}

/// `walls/measured`: the walls `record` measured, at their measured pose
/// (`None` when it measured none).
fn measured_entity(
    project: &Project,
    record: Option<&StationRecord>,
    ts: Timestamp,
) -> Option<SceneEntity> {
    let r = record.filter(|r| !r.walls_measured.is_empty())?;
    let mut points = Vec::new();
    for w in &r.walls_measured {
        outline(project, &w.id, &w.offset.mean, &mut points);
    }
    Some(lines_entity(MEASURED, points, AS_BUILT, ts))
}

/// `walls/as-built` and `walls/as-built-beyond`.
fn as_built_entities(
    project: &Project,
    as_built: &[AsBuiltWall],
    ts: Timestamp,
) -> [SceneEntity; 2] {
    let (mut within, mut beyond) = (Vec::new(), Vec::new());
    for w in as_built {
        let out = if w.within_tolerance {
            &mut within
        } else {
            &mut beyond
        };
        outline(project, &w.id, &w.estimate.mean, out);
    }
    [
        lines_entity("walls/as-built", within, AS_BUILT, ts),
        lines_entity("walls/as-built-beyond", beyond, AS_BUILT_BEYOND, ts),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{Runner, ScanSource};
    use rand::{Rng, SeedableRng};
    use std::collections::HashMap;

    /// What a viewer holds: the entities by id, after applying `u`.
    fn apply(view: &mut HashMap<String, SceneEntity>, u: &SceneUpdate) {
        for d in &u.deletions {
            if d.r#type == scene_entity_deletion::Type::All as i32 {
                view.clear();
            } else {
                view.remove(&d.id);
            }
        }
        for e in &u.entities {
            view.insert(e.id.clone(), e.clone());
        }
    }

    fn meta_of<'e>(e: &'e SceneEntity, key: &str) -> Option<&'e str> {
        (e.metadata.iter().find(|m| m.key == key)).map(|m| m.value.as_str())
    }

    /// The state of wall `i` at task `k` from the project's own build
    /// lists, as the drawing showed it when it was redrawn every station.
    fn expected(project: &Project, k: usize, i: usize, off_plan: &BTreeSet<&str>) -> &'static str {
        let w = &project.plan.walls[i];
        if off_plan.contains(w.id.as_str()) {
            "off-plan"
        } else if project.standing_at(k).contains(&i) {
            "standing"
        } else if project.tasks.get(k).is_some_and(|t| t.build.contains(&i)) {
            "being-built"
        } else {
            "not-yet-built"
        }
    }

    /// Replaying the stream in order gives, at every station, the build state
    /// a complete redraw gives: random off-plan walls, reflector colours,
    /// measured walls and forced snapshots; and it sends far fewer
    /// primitives than a redraw per station.
    #[test]
    fn replayed_changes_give_the_build_state_at_every_station() {
        let project = Project::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tasks/demo-floor.toml"
        ))
        .unwrap();
        let mut runner = Runner::new(&project, ScanSource::simulated(0.01, 0.005), 1);
        let records: Vec<StationRecord> = (0..project.tasks.len())
            .map(|k| runner.step(k).unwrap())
            .collect();
        assert!(records.iter().any(|r| !r.walls_measured.is_empty()));
        let (n, walls) = (project.tasks.len(), project.plan.walls.len());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        for round in 0..20 {
            let mut stream = DrawingStream::new(&project);
            let mut view = HashMap::new();
            let mut flagged: Vec<&str> = Vec::new();
            let (mut sent, mut snapshots, mut changes) = (0usize, 0usize, 0usize);
            let mut before: Vec<String> = Vec::new();
            let forced = round % 2 == 0;
            for k in 0..=n {
                if rng.random_bool(0.2) {
                    flagged.push(&project.plan.walls[rng.random_range(0..walls)].id);
                }
                let off_plan: BTreeSet<&str> = flagged.iter().copied().collect();
                let record = records.get(k).map(|r| {
                    let mut r = r.clone();
                    let ids = project.plan.reflectors.iter().map(|f| f.id.clone());
                    r.reflectors_used = ids.filter(|_| rng.random_bool(0.3)).collect();
                    if rng.random_bool(0.3) {
                        r.walls_measured.clear();
                    }
                    r
                });
                let at = DrawingAt {
                    k,
                    record: record.as_ref(),
                    off_plan: &off_plan,
                    as_built: &[],
                };
                let ts = Timestamp::new(k as u32, 0);
                let u = stream.update(&project, &at, forced && rng.random_bool(0.05), ts);
                let all = u
                    .deletions
                    .iter()
                    .any(|d| d.r#type == scene_entity_deletion::Type::All as i32);
                snapshots += usize::from(all);
                assert!(k > 0 || all, "the first message is a snapshot");
                sent += (u.entities.iter())
                    .map(|e| e.lines.len() + e.cylinders.len() + e.arrows.len())
                    .sum::<usize>();
                apply(&mut view, &u);

                let mut now = Vec::new();
                for (i, w) in project.plan.walls.iter().enumerate() {
                    let e = &view[&wall_id(&w.id)];
                    let want = expected(&project, k, i, &off_plan);
                    assert_eq!(meta_of(e, "state"), Some(want), "wall {} at {k}", w.id);
                    now.push(want.to_string());
                }
                for rf in &project.plan.reflectors {
                    let e = &view[&format!("reflector/{}", rf.id)];
                    let want = match &record {
                        Some(r) if r.reflectors_used.contains(&rf.id) => "used",
                        Some(r) if r.reflectors_predicted.contains(&rf.id) => "predicted",
                        Some(_) => "hidden",
                        None => "predicted",
                    };
                    assert_eq!(meta_of(e, "look"), Some(want));
                    now.push(want.to_string());
                }
                // What changed for a viewer: walls and reflectors, the current
                // station, the measured walls.
                changes += 2 + (now.iter().zip(&before)).filter(|(a, b)| a != b).count();
                before = now;
                assert_eq!(view["stations"].arrows.len(), n);
                let current = view.get(CURRENT).and_then(|e| meta_of(e, "task"));
                assert_eq!(current, project.tasks.get(k).map(|t| t.id.as_str()));
                let measured = record
                    .as_ref()
                    .is_some_and(|r| !r.walls_measured.is_empty());
                assert_eq!(
                    view.contains_key(MEASURED),
                    measured,
                    "walls/measured at {k}"
                );
                // Nothing else lingers.
                let others = view.len() - walls - project.plan.reflectors.len();
                assert_eq!(
                    others,
                    2 + usize::from(k < n) + usize::from(measured),
                    "{:?}",
                    view.keys()
                );
            }
            // Snapshots at most double what changed (and the first and the
            // one a change count triggers cost a snapshot each).
            let size = walls + 1 + project.plan.reflectors.len() + n + 2;
            if !forced {
                assert!(
                    sent <= 2 * (size + changes),
                    "sent {sent} primitives for {changes} changes (snapshot {size})"
                );
            }
            assert!(snapshots >= 1);
        }
    }
}
