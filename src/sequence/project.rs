//! [`Project`]: a task file checked against its drawing.

use super::error::{Location, SequenceError, SequenceErrorKind as K};
use super::scene::Scene;
use super::task_file::TaskFile;
use crate::geom::{Point, Pose, pose};
use crate::lidar::LidarModel;
use crate::plan::{ImportOptions, LayerRoles, SitePlan, Units, normalise_layer_name};
use crate::verify::Tolerance;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Task files larger than this are not a build sequence (10,000 tasks are
/// about 1 MB; parsing holds several times the file).
const MAX_TASK_FILE_BYTES: u64 = 16 << 20;

/// One construction station in sequence order.
#[derive(Clone, Debug)]
pub struct Task {
    /// Task id, unique in the file.
    pub id: String,
    /// The drawing's station id, when the task names one.
    pub station: Option<String>,
    /// Planned pose (`world_from_robot`), metres and radians.
    pub planned: Pose,
    /// Walls built at this task, AFTER the robot has localized here (indices into `plan.walls`).
    pub build: Vec<usize>,
}

/// A validated build sequence: the drawing, the sensor, the tolerance and the tasks.
#[derive(Clone, Debug)]
pub struct Project {
    /// The task file it came from.
    pub task_file: PathBuf,
    /// The site drawing.
    pub plan: SitePlan,
    /// Layer roles used to read it.
    pub layers: LayerRoles,
    /// The lidar model.
    pub lidar: LidarModel,
    /// The wheel odometry's error model (`[odometry]`), for `track`.
    pub odometry: crate::track::OdometryModel,
    /// Placement tolerance.
    pub tolerance: Tolerance,
    /// Tasks in build order.
    pub tasks: Vec<Task>,
}

impl Project {
    /// Reads a task file and its drawing, and checks one against the other.
    pub fn load(path: impl AsRef<Path>) -> Result<Project, SequenceError> {
        let path = path.as_ref();
        let err = |kind| SequenceError::new(path, None, kind);
        let meta = std::fs::metadata(path).map_err(|e| err(K::Io(e)))?;
        if meta.len() > MAX_TASK_FILE_BYTES {
            return Err(err(K::BadValue(format!(
                "the task file is {} bytes; task files above {MAX_TASK_FILE_BYTES} bytes are refused",
                meta.len()
            ))));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(K::Io(e)))?;
        Project::from_toml(path, &text)
    }

    /// Checks task-file text as if it were read from `path` (plan paths are
    /// relative to `path`'s folder).
    pub fn from_toml(path: &Path, text: &str) -> Result<Project, SequenceError> {
        Project::from_toml_with_plan(path, text, |plan_path, opts| {
            if !plan_path.is_file() {
                return Err(K::MissingPlan(plan_path.to_path_buf()));
            }
            SitePlan::load(plan_path, opts).map_err(K::Plan)
        })
    }

    /// [`Project::from_toml`] with the drawing supplied by `load_plan`, called
    /// once with the `[plan] file` path (joined to `path`'s folder) and the
    /// import options the task file asks for. For callers that hold the
    /// drawing already (a fuzzer, a test, a server); errors it returns are
    /// reported at the `file` key.
    pub fn from_toml_with_plan(
        path: &Path,
        text: &str,
        load_plan: impl FnOnce(&Path, &ImportOptions) -> Result<SitePlan, K>,
    ) -> Result<Project, SequenceError> {
        let reader = Reader { path, text };
        let file = reader.parse()?;
        let units_override = reader.units_override(&file)?;

        let base = path.parent().unwrap_or(Path::new("."));
        let plan_path = base.join(file.plan.file.get_ref());
        let opts = ImportOptions {
            units_override,
            roles: file.layers.clone(),
        };
        let mut plan =
            load_plan(&plan_path, &opts).map_err(|k| reader.at(file.plan.file.span().start, k))?;
        reader.check_plan(&file, &plan)?;
        if let Some(survey) = &file.plan.survey {
            // After the checks: they are about the drawing as drawn.
            let survey_path = base.join(survey.get_ref());
            crate::plan::load_survey(&survey_path, &mut plan)
                .map_err(|e| reader.at(survey.span().start, K::Survey(e)))?;
        }
        if plan.reflectors.is_empty() {
            // A walls-only site is valid (an existing building, reflectors
            // gone); patterns that match nothing may also be a typo: say which.
            plan.warnings.push(if file.layers.reflectors.is_empty() {
                "[layers] reflectors = []: the site has no reflectors; every station is localized on its walls alone."
                    .to_string()
            } else {
                format!(
                    "the drawing {} has no reflectors (no CIRCLE or reflector block on a layer matching the [layers] reflectors patterns): every station is localized on its walls alone; `plansight check` tells whether they suffice. Set [layers] reflectors = [] to say the site has none.",
                    plan_path.display()
                )
            });
        }
        if file.tasks.is_empty() {
            return Err(SequenceError::new(path, None, K::NoTasks));
        }
        let tasks = reader.tasks(&file, &plan)?;

        Ok(Project {
            task_file: path.to_path_buf(),
            plan,
            layers: file.layers,
            lidar: file.lidar,
            odometry: file.odometry,
            tolerance: file.tolerance,
            tasks,
        })
    }

    /// Indices (into `plan.walls`) of the walls standing while the robot
    /// localizes at task `k`: those built by tasks `0..k`.
    pub fn standing_at(&self, k: usize) -> Vec<usize> {
        self.tasks[..k.min(self.tasks.len())]
            .iter()
            .flat_map(|t| t.build.iter().copied())
            .collect()
    }

    /// How many walls stand while the robot localizes at task `k`:
    /// `standing_at(k).len()`, without listing them. The walls of
    /// `scene_at(k)` are the first this many of `scene_at(tasks.len())`'s.
    pub fn standing_count(&self, k: usize) -> usize {
        self.tasks[..k.min(self.tasks.len())]
            .iter()
            .map(|t| t.build.len())
            .sum()
    }

    /// The scene at task `k`: fixed structures, reflectors and the walls built
    /// before task `k` (the walls of task `k` itself are not standing yet).
    pub fn scene_at(&self, k: usize) -> Scene {
        Scene::from_plan(&self.plan, k, &self.standing_at(k))
    }

    /// The index of the task with this id.
    pub fn task_index(&self, id: &str) -> Option<usize> {
        self.tasks.iter().position(|t| t.id == id)
    }
}

/// A task file's text being read: errors point into it.
struct Reader<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Reader<'_> {
    /// An error of `kind` at byte `offset` of the text.
    fn at(&self, offset: usize, kind: K) -> SequenceError {
        SequenceError::new(
            self.path,
            Some(Location::of_offset(self.text, offset)),
            kind,
        )
    }

    /// The text parsed, with its `[layers]`, `[lidar]` and `[tolerance]`
    /// sections validated (an error at the offending key when found).
    fn parse(&self) -> Result<TaskFile, SequenceError> {
        let (path, text) = (self.path, self.text);
        let file: TaskFile = toml::from_str(text).map_err(|e| {
            let location = e.span().map(|s| Location::of_offset(text, s.start));
            SequenceError::new(path, location, K::Toml(e.message().trim().to_string()))
        })?;

        let in_section = |section: &str, m: String| {
            let location = key_offset(text, section, &m).map(|o| Location::of_offset(text, o));
            SequenceError::new(path, location, K::BadValue(m))
        };
        file.layers
            .validate()
            .map_err(|m| in_section("layers", m))?;
        file.lidar.validate().map_err(|m| in_section("lidar", m))?;
        file.tolerance
            .validate()
            .map_err(|m| in_section("tolerance", m))?;
        file.odometry
            .validate()
            .map_err(|m| in_section("odometry", m))?;
        Ok(file)
    }

    /// The `[plan] units` the file asks for, if any.
    fn units_override(&self, file: &TaskFile) -> Result<Option<Units>, SequenceError> {
        Ok(match &file.plan.units {
            Some(u) => {
                Some(u.get_ref().parse::<Units>().map_err(|m| {
                    self.at(u.span().start, K::BadValue(format!("[plan] units: {m}")))
                })?)
            }
            None => None,
        })
    }

    /// The loaded drawing has plausible units.
    fn check_plan(&self, file: &TaskFile, plan: &SitePlan) -> Result<(), SequenceError> {
        // Wrong units give a plan 1000× too large or small that loads fine and
        // then localizes nowhere (every station LOST for no stated reason).
        if let Some(m) = plan.units_implausible() {
            let offset = file
                .plan
                .units
                .as_ref()
                .map_or(file.plan.file.span().start, |u| u.span().start);
            return Err(self.at(offset, K::BadValue(format!("[plan] {m}"))));
        }
        Ok(())
    }

    /// The file's tasks checked against `plan`, in order: ids unique, planned
    /// poses on the drawing, every wall built once.
    fn tasks(&self, file: &TaskFile, plan: &SitePlan) -> Result<Vec<Task>, SequenceError> {
        let walls = WallIndex::new(plan);
        // Where each task id first appears (byte offset; the line is counted
        // only for the error: counting it for every task is quadratic).
        let mut first_at: HashMap<String, usize> = HashMap::new();
        let mut built_by: Vec<Option<usize>> = vec![None; plan.walls.len()];
        let mut tasks: Vec<Task> = Vec::with_capacity(file.tasks.len());
        for entry in &file.tasks {
            let t = entry.get_ref();
            let id = t.id.get_ref().clone();
            let id_at = t.id.span().start;
            if let Some(&first) = first_at.get(&id) {
                let first_line = Location::of_offset(self.text, first).line;
                return Err(self.at(id_at, K::DuplicateTask { id, first_line }));
            }
            first_at.insert(id.clone(), id_at);

            let planned = planned_pose(plan, t, &id)
                .map_err(|(off, k)| self.at(off.unwrap_or(entry.span().start), *k))?;
            self.check_on_drawing(plan, entry, &id, &planned)?;
            let build = self.build(plan, &walls, t, &id, &tasks, &mut built_by)?;
            tasks.push(Task {
                id,
                station: t.station.as_ref().map(|s| s.get_ref().clone()),
                planned,
                build,
            });
        }
        Ok(tasks)
    }

    /// Task `id`'s planned pose lies on the drawing.
    fn check_on_drawing(
        &self,
        plan: &SitePlan,
        entry: &toml::Spanned<super::task_file::TaskEntry>,
        id: &str,
        planned: &Pose,
    ) -> Result<(), SequenceError> {
        let t = entry.get_ref();
        let p = Point::new(planned.translation.x, planned.translation.y);
        // A station off the drawing is almost always a units mistake.
        let margin = 1e-3 + 1e-6 * plan.extents.size().norm();
        if !plan.extents.contains(&p, margin) {
            let e = &plan.extents;
            return Err(self.at(
                t.station
                    .as_ref()
                    .map_or(entry.span().start, |s| s.span().start),
                K::StationOutsideExtents {
                    task: id.to_string(),
                    x: p.x,
                    y: p.y,
                    min_x: e.min.x,
                    min_y: e.min.y,
                    max_x: e.max.x,
                    max_y: e.max.y,
                },
            ));
        }
        Ok(())
    }

    /// The walls task `t` (id `id`, the next after `tasks`) builds, as
    /// indices into `plan.walls`; `built_by` records which task built each.
    fn build(
        &self,
        plan: &SitePlan,
        walls: &WallIndex,
        t: &super::task_file::TaskEntry,
        id: &str,
        tasks: &[Task],
        built_by: &mut [Option<usize>],
    ) -> Result<Vec<usize>, SequenceError> {
        let mut build = Vec::new();
        for r in &t.build {
            let found = walls.resolve(r.get_ref()).ok_or_else(|| {
                self.at(
                    r.span().start,
                    K::UnknownWall {
                        task: id.to_string(),
                        reference: r.get_ref().clone(),
                        suggestions: walls.suggest(r.get_ref()),
                    },
                )
            })?;
            for w in found {
                if let Some(first) = built_by[w] {
                    let first_task = if first == tasks.len() {
                        id.to_string()
                    } else {
                        tasks[first].id.clone()
                    };
                    return Err(self.at(
                        r.span().start,
                        K::WallBuiltTwice {
                            task: id.to_string(),
                            wall: plan.walls[w].id.clone(),
                            reference: r.get_ref().clone(),
                            first_task,
                        },
                    ));
                }
                built_by[w] = Some(tasks.len());
                build.push(w);
            }
        }
        Ok(build)
    }
}

/// Byte offset of the key a validation message names (the first
/// `` `key` ``-like word of the message that starts a line in `[section]`),
/// else of the section header.
fn key_offset(text: &str, section: &str, message: &str) -> Option<usize> {
    let header = format!("[{section}]");
    let mut offset = 0;
    let mut in_section = false;
    let mut section_start = None;
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        if t.starts_with('[') {
            in_section = t.starts_with(&header);
            if in_section {
                section_start = Some(offset);
            }
        } else if in_section {
            let key: String = t
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if !key.is_empty()
                && message
                    .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                    .any(|w| w == key)
            {
                return Some(offset + line.len() - t.len());
            }
        }
        offset += line.len();
    }
    section_start
}

type Located<T> = Result<T, (Option<usize>, Box<K>)>;

/// The planned pose of a task: its station's, or its explicit `pose`.
fn planned_pose(plan: &SitePlan, t: &super::task_file::TaskEntry, id: &str) -> Located<Pose> {
    let bad = |off: Option<usize>, reason: &str| {
        Err((
            off,
            Box::new(K::BadTaskPose {
                task: id.to_string(),
                reason: reason.to_string(),
            }),
        ))
    };
    let heading_override = t.heading_deg.as_ref().map(|h| h.get_ref().to_radians());
    if let Some(h) = &t.heading_deg
        && !h.get_ref().is_finite()
    {
        return bad(Some(h.span().start), "heading_deg must be a finite number");
    }
    match (&t.station, &t.pose) {
        (Some(s), None) => {
            let Some(st) = plan.station(s.get_ref()) else {
                let ids: Vec<&str> = plan.stations.iter().map(|s| s.id.as_str()).collect();
                return Err((
                    Some(s.span().start),
                    Box::new(K::UnknownStation {
                        task: id.to_string(),
                        station: s.get_ref().clone(),
                        suggestions: closest(s.get_ref(), ids.iter().copied()),
                    }),
                ));
            };
            let Some(heading) = heading_override.or(st.heading) else {
                return bad(
                    Some(s.span().start),
                    &format!(
                        "station `{}` is a POINT without heading: add heading_deg to the task",
                        st.id
                    ),
                );
            };
            Ok(pose(st.position.x, st.position.y, heading))
        }
        (None, Some(p)) => {
            let v = p.get_ref();
            if ![v.x, v.y, v.heading_deg].iter().all(|c| c.is_finite()) {
                return bad(
                    Some(p.span().start),
                    "pose x, y and heading_deg must be finite numbers",
                );
            }
            if heading_override.is_some() {
                return bad(
                    Some(p.span().start),
                    "give heading_deg inside pose, not beside it",
                );
            }
            let s = plan.scale_to_m;
            Ok(pose(v.x * s, v.y * s, v.heading_deg.to_radians()))
        }
        (Some(s), Some(_)) => bad(
            Some(s.span().start),
            "give either `station` or `pose`, not both",
        ),
        (None, None) => bad(
            None,
            "needs a `station` (an id from the drawing) or a `pose`",
        ),
    }
}

/// Up to three names close to `name` (case-insensitive Jaro–Winkler).
fn closest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Vec<String> {
    let lower = name.to_lowercase();
    let mut scored: Vec<(f64, &str)> = candidates
        .map(|c| (strsim::jaro_winkler(&lower, &c.to_lowercase()), c))
        .filter(|(s, _)| *s > 0.8)
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    scored.dedup_by(|a, b| a.1 == b.1);
    scored
        .into_iter()
        .take(3)
        .map(|(_, c)| c.to_string())
        .collect()
}

/// Wall lookup by handle or by layer.
struct WallIndex {
    by_handle: HashMap<String, usize>,
    by_layer: HashMap<String, Vec<usize>>,
    names: Vec<String>,
}

impl WallIndex {
    fn new(plan: &SitePlan) -> WallIndex {
        let mut by_handle = HashMap::new();
        let mut by_layer: HashMap<String, Vec<usize>> = HashMap::new();
        for (i, w) in plan.walls.iter().enumerate() {
            by_handle.insert(w.id.to_uppercase(), i);
            by_layer
                .entry(w.source.layer.to_uppercase())
                .or_default()
                .push(i);
            let short = normalise_layer_name(&w.source.layer).to_uppercase();
            if short != w.source.layer.to_uppercase() {
                by_layer.entry(short).or_default().push(i);
            }
        }
        let mut names: Vec<String> = plan.walls.iter().map(|w| w.id.clone()).collect();
        names.extend(plan.walls.iter().map(|w| w.source.layer.clone()));
        names.sort();
        names.dedup();
        WallIndex {
            by_handle,
            by_layer,
            names,
        }
    }

    /// A handle names one wall; a layer names all walls on it.
    fn resolve(&self, reference: &str) -> Option<Vec<usize>> {
        let key = reference.trim().to_uppercase();
        if let Some(&i) = self.by_handle.get(&key) {
            return Some(vec![i]);
        }
        self.by_layer.get(&key).cloned()
    }

    fn suggest(&self, reference: &str) -> Vec<String> {
        closest(reference, self.names.iter().map(String::as_str))
    }
}
