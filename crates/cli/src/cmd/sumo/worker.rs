//! `riskfield sumo worker` (hidden): one SUMO run of a batch in this process.

use super::*;

#[derive(Debug, clap::Args)]
pub(super) struct WorkerArgs {
    /// Batch output folder.
    out: PathBuf,
    /// Job file.
    job: PathBuf,
}

/// Ends this worker (SIGABRT) once the batch process that started it is gone (killed from
/// outside: it can no longer record this run), so that a rerun of the batch never drives the
/// same run beside a leftover worker writing into the same run folder.
fn stop_when_orphaned() {
    let parent = std::os::unix::process::parent_id();
    std::thread::spawn(move || loop {
        std::thread::sleep(std::time::Duration::from_millis(100));
        if std::os::unix::process::parent_id() != parent {
            eprintln!("riskfield sumo worker: the batch process {parent} that started this worker is gone; stopping");
            std::process::abort();
        }
    });
}

pub(super) fn worker(w: WorkerArgs) -> Result<()> {
    stop_when_orphaned();
    let text = std::fs::read_to_string(&w.job)
        .with_context(|| format!("{}: cannot read", w.job.display()))?;
    let job: Job = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}:{}: {e}", w.job.display(), e.line()))?;
    // A run to watch goes to sumo-gui over TraCI, through the same helper as libsumo's.
    let backend = if job.sumo.gui {
        Backend::Traci
    } else {
        Backend::Libsumo
    };
    // The run's log starts with SUMO's command line: the scenario's config and what riskfield
    // added to it.
    let mut shown = job.sumo.clone();
    shown.out_dir = Some(w.out.join("runs").join(&job.run));
    if let Ok(args) = shown.args() {
        eprintln!("sumo command line: {}", args.join(" "));
    }
    let mut sim = LibsumoSim::with_backend(backend).map_err(|e| anyhow::anyhow!("{e}"))?;
    batch::run_job(&mut sim, &w.out, &job)?;
    Ok(())
}
