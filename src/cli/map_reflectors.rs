//! `plansight map-reflectors`: where the reflectors really stand, from one
//! scan per station, written as a survey the next run reads.

use super::{Outcome, print_report, stem, warn_survey};
use anyhow::{Context, Result, bail};
use plansight::lidar::{Scan, StationTiming, StopParams, read_timed_scans, scans_for_tasks};
use plansight::mapping::{MapParams, map_reflectors, write_mapped_dxf};
use plansight::pipeline::ScanSource;
use plansight::plan::survey_text;
use plansight::sequence::Project;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The task file (TOML).
    tasks: PathBuf,
    /// Read scans from DIR/<task-id>.csv (what `plansight simulate` writes).
    #[arg(long, value_name = "DIR", required_unless_present = "bag")]
    scans: Option<PathBuf>,
    /// Take the scans from a ROS 2 bag (directory or .mcap) or a CARMEN log.
    #[arg(long, value_name = "PATH", conflicts_with = "scans")]
    bag: Option<PathBuf>,
    /// With --bag: a `task_id,time` CSV naming when the robot stood at each
    /// station (default: detect the robot's stops and take them in order).
    #[arg(long, value_name = "CSV", requires = "bag")]
    stations: Option<PathBuf>,
    /// With --bag: the LaserScan topic (default: the only one).
    #[arg(long, requires = "bag")]
    topic: Option<String>,
    /// Output directory (default out/<task-file-stem>/map-reflectors/).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print the result as JSON instead of the table.
    #[arg(long)]
    json: bool,
}

/// Maps the reflectors; writes reflectors.csv, the drawing copy and the table.
pub fn run(a: Args) -> Result<Outcome> {
    let project = Project::load(&a.tasks)?;
    warn_survey(&project);
    let scans = scans(&a, &project)?;
    let out = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("out")
            .join(stem(&a.tasks))
            .join("map-reflectors")
    });
    std::fs::create_dir_all(&out)
        .with_context(|| format!("creating output directory {}", out.display()))?;

    let map = map_reflectors(&project, &scans, &MapParams::for_project(&project));

    let csv = out.join("reflectors.csv");
    let comment = format!(
        "plansight map-reflectors {}: id,x,y in drawing units ({}), sigma_mm the 1-sigma along the weakest direction.\nUse it as [plan] survey = \"...\" in the task file.",
        a.tasks.display(),
        project.plan.units
    );
    let rows = map.survey_rows(&project);
    std::fs::write(&csv, survey_text(&rows, project.plan.scale_to_m, &comment))
        .with_context(|| format!("writing {}", csv.display()))?;
    let dxf_name = format!(
        "{}-mapped.dxf",
        project
            .plan
            .path
            .file_stem()
            .map_or("plan".into(), |s| s.to_string_lossy())
    );
    let dxf = out.join(dxf_name);
    write_mapped_dxf(&project, &map, &dxf)?;
    let table = map.render_table();
    let table_path = out.join("map-reflectors.txt");
    std::fs::write(&table_path, &table)
        .with_context(|| format!("writing {}", table_path.display()))?;
    let json_path = out.join("map-reflectors.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&map)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    print_report(&map, a.json, |_| {
        format!(
            "{table}\nwritten: {}, {}, {}, {}\n",
            csv.display(),
            dxf.display(),
            table_path.display(),
            json_path.display()
        )
    })?;
    Ok(Outcome::Ok)
}

/// One scan per task, from the CSV directory or the bag.
fn scans(a: &Args, project: &Project) -> Result<Vec<Scan>> {
    if let Some(dir) = &a.scans {
        if !dir.is_dir() {
            bail!("--scans {}: not a directory", dir.display());
        }
        let source = ScanSource::CsvDir(dir.clone());
        return (0..project.tasks.len())
            .map(|k| Ok(source.scan_for(project, 0, k)?.0))
            .collect();
    }
    let Some(bag) = &a.bag else {
        bail!("give --scans DIR or --bag PATH");
    };
    let timed = read_timed_scans(bag, a.topic.as_deref())?;
    let ids: Vec<String> = project.tasks.iter().map(|t| t.id.clone()).collect();
    let by = match &a.stations {
        Some(csv) => StationTiming::Csv(csv.clone()),
        None => StationTiming::Stops(StopParams::default()),
    };
    Ok(scans_for_tasks(&timed, &ids, &by)?)
}
