//! The commands of the `plansight` binary, one file each: its clap `Args` and
//! its `run`. Binary-only glue (the library never sees it).

pub mod advise;
pub mod check;
pub mod eval;
pub mod example;
pub mod icp;
pub mod inspect;
pub mod locate;
pub mod map_reflectors;
pub mod node;
pub mod plan;
pub mod predict;
pub mod run;
pub mod scans;
pub mod simulate;
pub mod track;

use anyhow::{Context, Result};
use plansight::sequence::Project;
use std::io::Write;
use std::path::Path;

/// Prints the survey's warnings (a surveyed reflector far from its drawn
/// spot) to stderr: they do not stop a command, but a swapped id would
/// quietly mislocalize every station that sees it.
pub fn warn_survey(project: &Project) {
    for w in project.plan.survey.iter().filter_map(|r| r.warning()) {
        eprintln!("plansight: warning: {w}");
    }
}

/// What a command wants the process to exit with.
pub enum Outcome {
    Ok,
    CheckFailed,
}

impl Outcome {
    /// `Ok` when `passed`, else `CheckFailed`.
    pub fn passed(passed: bool) -> Outcome {
        if passed {
            Outcome::Ok
        } else {
            Outcome::CheckFailed
        }
    }
}

/// Whether the error is a closed stdout (e.g. `plansight plan … | head`).
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .map(|io| io.kind())
            .or_else(|| {
                c.downcast_ref::<serde_json::Error>()
                    .and_then(|j| j.io_error_kind())
            })
            == Some(std::io::ErrorKind::BrokenPipe)
    })
}

/// The index of task `id`, or an error listing the tasks there are.
pub fn task_index(project: &Project, tasks: &Path, id: &str) -> Result<usize> {
    project.task_index(id).with_context(|| {
        let ids: Vec<&str> = project.tasks.iter().map(|t| t.id.as_str()).collect();
        format!(
            "no task `{id}` in {} (tasks: {})",
            tasks.display(),
            ids.join(", ")
        )
    })
}

/// Prints `v` as pretty JSON and a newline.
pub fn print_json(v: &impl serde::Serialize) -> Result<()> {
    let mut out = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, v).context("writing JSON to stdout")?;
    writeln!(out)?;
    Ok(())
}

/// `println!` that returns the error (a closed pipe: `plansight run | head`)
/// instead of panicking.
macro_rules! say {
    ($($t:tt)*) => {
        $crate::cli::print_text(&format!("{}\n", format_args!($($t)*)))
    };
}
pub(crate) use say;

/// Prints `s` as it is.
pub fn print_text(s: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(s.as_bytes())?;
    out.flush()?;
    Ok(())
}

/// Prints `v` as JSON with `json`, else the text `render` makes of it.
pub fn print_report<T: serde::Serialize>(
    v: &T,
    json: bool,
    render: impl Fn(&T) -> String,
) -> Result<()> {
    if json {
        print_json(v)
    } else {
        print_text(&render(v))
    }
}

/// A progress bar on stderr with `template`, hidden when `hidden` or when
/// stderr is not a terminal.
pub fn progress_bar(len: u64, hidden: bool, template: &str) -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    let bar = ProgressBar::new(len);
    if hidden || !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(ProgressStyle::with_template(template).unwrap_or(ProgressStyle::default_bar()));
    bar
}

/// The file stem of a task file, for default output directories.
pub fn stem(p: &Path) -> String {
    p.file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().into_owned())
}

/// Writes `as-built.json` and `as-built.dxf` of `walls` under `out` (nothing
/// when no wall was measured) and says so unless `quiet`.
pub fn write_as_built(
    out: &Path,
    project: &Project,
    walls: &[plansight::verify::AsBuiltWall],
    quiet: bool,
) -> Result<()> {
    if walls.is_empty() {
        return Ok(());
    }
    let json = out.join("as-built.json");
    plansight::report::write_as_built_json(project, walls, &json)
        .with_context(|| format!("writing {}", json.display()))?;
    let dxf = out.join("as-built.dxf");
    plansight::report::write_as_built_dxf(project, walls, &dxf)?;
    if !quiet {
        let beyond = walls.iter().filter(|w| !w.within_tolerance).count();
        say!(
            "as built: {} walls measured, {beyond} beyond the wall tolerance: {}, {}",
            walls.len(),
            json.display(),
            dxf.display()
        )?;
    }
    Ok(())
}
