//! `riskfield sumo replay`: a finished run's FCD shown again in sumo-gui.

use super::run::check_gui;
use super::*;

#[derive(Debug, clap::Args)]
pub(super) struct ReplayArgs {
    /// The run's folder: `OUT/runs/<run>` of `riskfield sumo run` (with its `fcd.xml`).
    #[arg(long)]
    run: PathBuf,
    /// sumo-gui's delay between steps (ms; 100 is real time at 0.1 s steps).
    #[arg(long, default_value_t = 100.0, value_parser = non_negative)]
    delay: f64,
    /// Stop the replay after the record of this time (s).
    #[arg(long, value_parser = non_negative)]
    until: Option<f64>,
    /// At the end, write a screenshot of the view (PNG) to this file.
    #[arg(long, value_name = "PNG")]
    screenshot: Option<PathBuf>,
    /// With --screenshot: centre the view on this vehicle and zoom in (default: the first ego).
    #[arg(long, value_name = "ID")]
    track: Option<String>,
}

pub(super) fn replay(a: ReplayArgs) -> Result<()> {
    let job_file = a.run.join("job.json");
    let text = std::fs::read_to_string(&job_file).with_context(|| {
        format!(
            "{}: cannot read (give --run OUT/runs/<run> of a finished riskfield sumo run)",
            job_file.display()
        )
    })?;
    let job: Job = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}:{}: {e}", job_file.display(), e.line()))?;
    let fcd = a.run.join("fcd.xml");
    if !fcd.is_file() {
        bail!(
            "{}: no FCD output in this run (it was made with --no-fcd)",
            fcd.display()
        );
    }
    let tracks = read_tracks(&fcd)?;
    check_gui()?;
    // Frames by time: (id, vType, x, y, angle, speed) of every vehicle recorded then.
    type Frame = (String, String, f64, f64, f64, f64);
    let mut frames: std::collections::BTreeMap<i64, Vec<Frame>> = Default::default();
    for tr in &tracks {
        let ty = tr.vtype.clone().unwrap_or_else(|| "DEFAULT_VEHTYPE".into());
        for r in &tr.records {
            frames
                .entry((r.t * 1000.0).round() as i64)
                .or_default()
                .push((tr.vehicle.clone(), ty.clone(), r.x, r.y, r.angle, r.speed));
        }
    }
    // The scenario without its own demand (--scale 0): its vTypes, routes and drawings, no
    // vehicles but the recorded ones.
    let mut sumo = job.sumo.clone();
    sumo.gui = true;
    sumo.out_dir = None;
    sumo.fcd = false;
    sumo.ssm = false;
    sumo.load_state = None;
    sumo.scale = Some(0.0);
    let extra = a.run.join("builtin.add.xml");
    if extra.is_file() {
        sumo.extra_additional.push(extra);
    }
    let mut args = sumo.args()?;
    args.extend(["--delay".into(), a.delay.to_string()]);
    let egos: Vec<String> = job.drivers.iter().map(|d| d.id.clone()).collect();
    let mut sim = LibsumoSim::with_backend(Backend::Traci).map_err(|e| anyhow::anyhow!("{e}"))?;
    use riskfield_cosim::TrafficSim as _;
    sim.start(&args).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut shown = 0usize;
    let mut last = None;
    for (&ms, frame) in &frames {
        let t = ms as f64 / 1000.0;
        if a.until.is_some_and(|u| t > u + 1e-9) {
            break;
        }
        sim.replay_frame(t, frame, &egos)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        shown += 1;
        last = Some(frame);
    }
    if let Some(png) = &a.screenshot {
        let png = if png.is_absolute() {
            png.clone()
        } else {
            std::env::current_dir()?.join(png)
        };
        let track = a.track.clone().or_else(|| egos.first().cloned());
        if let (Some(id), Some(frame)) = (track, last) {
            if let Some(f) = frame.iter().find(|f| f.0 == id) {
                sim.focus(f.2, f.3, 6000.0)
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
        sim.screenshot(&png).map_err(|e| anyhow::anyhow!("{e}"))?;
        println!("screenshot in {}", png.display());
    }
    sim.close().map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "replayed {shown} steps of {} vehicles from {}",
        tracks.len(),
        fcd.display()
    );
    Ok(())
}

fn read_tracks(path: &Path) -> Result<Vec<riskfield_fit::fcd::FcdTrack>> {
    Ok(riskfield_fit::fcd::read_fcd_tracks(path)?)
}
