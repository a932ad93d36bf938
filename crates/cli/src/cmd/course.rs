//! `riskfield course`: the night-course SUMO scenario, and course files from SUMO networks.
//!
//! - `course export --scenario DIR --out course.json` (the route `ego` of the scenario), or
//!   `course export --net N.net.xml --route E1,E2,... [--lane 0] [--obstacles FILE] --out F`;
//! - `course generate --out-dir DIR` writes the night course (then run netconvert, see
//!   `scripts/regen-night-course.sh`);
//! - `course plot (--course F | --scenario DIR) --out map.png` draws a course map.

use anyhow::{bail, Context, Result};
use riskfield_model::course::CourseFile;
use riskfield_plot::{course_map, CourseMap};
use riskfield_scenario::generate::write_scenario;
use riskfield_scenario::{CourseDesign, ExportRequest, Network, Polyline};
use std::path::{Path, PathBuf};

/// Options of `riskfield course`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(Debug, clap::Subcommand)]
enum Sub {
    /// Write a course file (JSON) from a SUMO scenario or network.
    Export(ExportArgs),
    /// Write the night-course scenario files (plain XML, routes, drawings, .sumocfg).
    Generate(GenerateArgs),
    /// Draw a course as a map with its obstacles (PNG or SVG by extension).
    Plot(PlotArgs),
}

/// Where a course comes from.
#[derive(Debug, clap::Args)]
struct Source {
    /// Scenario folder (or its .sumocfg): its network, route `ego`, stopped vehicles.
    #[arg(long, conflicts_with_all = ["net", "route", "obstacles"], required_unless_present_any = ["net", "commonroad", "ngsim"])]
    scenario: Option<PathBuf>,
    /// SUMO network (.net.xml).
    #[arg(long, requires = "route")]
    net: Option<PathBuf>,
    /// Edge ids of the route, in driving order, comma separated.
    #[arg(long, value_delimiter = ',', value_name = "EDGE1,EDGE2,...")]
    route: Vec<String>,
    /// Lane index to follow (0 = rightmost).
    #[arg(long, default_value_t = 0)]
    lane: usize,
    /// Route or additional files whose stopped vehicles are the obstacles (repeatable).
    #[arg(long, value_name = "FILE")]
    obstacles: Vec<PathBuf>,
    /// Target speed written to the course file (m/s) [default: 20; with --commonroad the
    /// lanelet's speed limit, else the vehicle's first speed].
    #[arg(long)]
    target_speed: Option<f64>,
}

impl Source {
    fn request(&self) -> Result<ExportRequest> {
        let target_speed = self.target_speed.unwrap_or(20.0);
        if !(target_speed.is_finite() && target_speed >= 0.0) {
            bail!(
                "--target-speed {}: must be a non-negative number",
                target_speed
            );
        }
        let mut req = match (&self.scenario, &self.net) {
            (Some(dir), _) => ExportRequest::from_scenario(dir, self.lane)?,
            (None, Some(net)) => ExportRequest {
                net: net.clone(),
                route: self.route.clone(),
                lane: self.lane,
                obstacle_files: self.obstacles.clone(),
                target_speed,
            },
            (None, None) => bail!("give --scenario DIR or --net FILE --route EDGES"),
        };
        req.target_speed = target_speed;
        Ok(req)
    }
}

#[derive(Debug, clap::Args)]
struct ExportArgs {
    #[command(flatten)]
    source: Source,
    /// A CommonRoad scenario (XML 2018b or 2020a): the course of recorded vehicle --vehicle,
    /// the centre lines of the lanelets it drives chained through successors.
    #[arg(long, value_name = "FILE", requires = "vehicle", conflicts_with_all = ["scenario", "net", "route", "obstacles"])]
    commonroad: Option<PathBuf>,
    /// NGSIM instead (the course of vehicle --vehicle on its straight lane).
    #[command(flatten)]
    ngsim: super::real::NgsimArgs,
    /// With --commonroad: the vehicle (dynamic obstacle) id.
    #[arg(long, value_name = "ID")]
    vehicle: Option<String>,
    /// With --commonroad: which lane segment (0 = the lane it starts in; each lane change
    /// starts the next).
    #[arg(long, default_value_t = 0, value_name = "K")]
    segment: usize,
    /// Output course file (JSON).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct GenerateArgs {
    /// Folder to write into (created if missing).
    #[arg(long, default_value = "sumo-scenarios/night-course")]
    out_dir: PathBuf,
}

#[derive(Debug, clap::Args)]
struct PlotArgs {
    /// A course file (JSON) to draw; lane edges are drawn at +-lane_width/2.
    #[arg(
        long,
        conflicts_with = "scenario",
        required_unless_present = "scenario"
    )]
    course: Option<PathBuf>,
    /// A scenario folder: draws every lane edge of its route from the network.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Output image (.png or .svg).
    #[arg(long)]
    out: PathBuf,
    /// Title above the map.
    #[arg(long, default_value = "")]
    title: String,
    /// Image width and height in pixels (each 64 to 8192).
    #[arg(long, default_value = "1600,1200", value_delimiter = ',', num_args = 2, value_parser = clap::value_parser!(u32).range(64..=8192))]
    size: Vec<u32>,
    /// Half width of the close-up around each obstacle (m, at most 1000); 0 for none.
    #[arg(long, default_value_t = 25.0, value_parser = closeup_width)]
    closeup: f64,
}

/// `--closeup`: a finite half width from 0 to 1000 m (a wider close-up shows the whole course
/// anyway; 1e308 once made the axis labelling loop without end).
fn closeup_width(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=1000.0).contains(&v) => Ok(v),
        _ => Err(format!(
            "{} must be a number of metres from 0 to 1000",
            super::common::cap(s)
        )),
    }
}

/// Runs the command.
pub fn run(a: Args) -> Result<()> {
    match a.command {
        Sub::Export(e) => export(e),
        Sub::Generate(g) => generate(g),
        Sub::Plot(p) => plot(p),
    }
}

fn export(a: ExportArgs) -> Result<()> {
    if let Some(f) = &a.commonroad {
        let id = a.vehicle.as_deref().expect("clap requires --vehicle");
        return super::real::export_course(f, id, a.segment, a.source.target_speed, &a.out);
    }
    if let Some(scn) = a.ngsim.read()? {
        let f = a.ngsim.ngsim.as_deref().expect("read gave a scenario");
        let Some(id) = a.vehicle.as_deref() else {
            bail!("--ngsim needs --vehicle ID")
        };
        if a.source.scenario.is_some() || a.source.net.is_some() || !a.source.obstacles.is_empty() {
            bail!("--ngsim: --scenario, --net and --obstacles do not apply (the course is the vehicle's lane)");
        }
        return super::real::export_course_of(
            &scn,
            f,
            id,
            a.segment,
            a.source.target_speed,
            &a.out,
        );
    }
    let file = a.source.request()?.export()?;
    save_json(&file, &a.out)
}

fn save_json(file: &CourseFile, out: &Path) -> Result<()> {
    super::common::write_course(out, file)
}

fn generate(a: GenerateArgs) -> Result<()> {
    std::fs::create_dir_all(&a.out_dir)
        .with_context(|| format!("{}: cannot create", a.out_dir.display()))?;
    write_scenario(&CourseDesign::night_course(), &a.out_dir)?;
    Ok(())
}

fn plot(a: PlotArgs) -> Result<()> {
    let (file, lane_edges) = match (&a.course, &a.scenario) {
        (Some(path), _) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("{}: cannot read", path.display()))?;
            let file: CourseFile = serde_json::from_str(
                text.strip_prefix('\u{feff}').unwrap_or(&text),
            )
            .map_err(|e| anyhow::anyhow!("{}:{}:{}: {e}", path.display(), e.line(), e.column()))?;
            let line = Polyline::new(file.centerline.iter().copied());
            let half = file.lane_width / 2.0;
            let edges = [-half, half]
                .map(|d| line.offset(d).points().to_vec())
                .to_vec();
            (file, edges)
        }
        (None, Some(dir)) => {
            let req = ExportRequest::from_scenario(dir, 0)?;
            let file = req.export()?;
            let net = Network::read(&req.net)?;
            let mut edges = Vec::new();
            for id in &req.route {
                let edge = net.edge(id).expect("export checked the route");
                for lane in &edge.lanes {
                    for d in [-lane.width / 2.0, lane.width / 2.0] {
                        edges.push(lane.shape.offset(d).points().to_vec());
                    }
                }
            }
            (file, edges)
        }
        (None, None) => bail!("give --course FILE or --scenario DIR"),
    };
    let map = CourseMap {
        title: a.title,
        centerline: file.centerline,
        lane_edges,
        obstacles: file.obstacles,
        obstacle_diameter: file.obstacle_diameter,
        closeup_half_width: a.closeup.max(0.0),
    };
    super::common::create_parent(&a.out)?;
    course_map(&map, &a.out, (a.size[0], a.size[1]))?;
    Ok(())
}
