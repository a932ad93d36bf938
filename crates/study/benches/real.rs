//! Criterion benchmark of a pooled real-driver fit (issue 15: 2,000 states with road users in
//! at most 1 s on one core): the `path` model, every vehicle of the two larger shipped
//! CommonRoad files (US-101 2020a and Lankershim: 46 vehicles, 2,209 states, 2,163 samples),
//! each lane segment under its own course and its file's other vehicles as road users, one
//! pool; at the preview 1.2 s and over the paper's four previews, no intervals, one rayon
//! thread. Reading and course building are included.
//!
//! `cargo bench -p riskfield-study --bench real`

use criterion::{criterion_group, criterion_main, Criterion};
use riskfield_fit::driving::Group;
use riskfield_fit::profile1d::Search;
use riskfield_fit::trial::{fit_trial_pooled, TrialOptions};
use riskfield_fit::FitOptions;
use riskfield_model::RiskKind;
use riskfield_study::real::{all_vehicles, traffic_of, Setup};
use std::path::PathBuf;

fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/commonroad")
        .join(name)
}

fn pooled(preview: Search) -> (usize, usize) {
    let setup = Setup::new(RiskKind::Path);
    let mut data = Vec::new();
    for f in ["USA_US101-4_1_T-1.xml", "USA_Lanker-1_1_T-1.xml"] {
        let scn = riskfield_scenario::commonroad::read(&shipped(f)).unwrap();
        let traffic = traffic_of(&scn).unwrap();
        let vs: Vec<_> = all_vehicles(&scn, &setup, 1.2)
            .unwrap()
            .into_iter()
            .filter_map(|(_, v)| v.ok())
            .collect();
        data.push((scn.vehicle_states(), traffic, vs));
    }
    let groups: Vec<Group<'_>> = data
        .iter()
        .flat_map(|(_, t, vs)| vs.iter().flat_map(move |v| v.groups(Some(t))))
        .collect();
    let opts = TrialOptions {
        preview,
        width: None,
        fit: FitOptions {
            intervals: false,
            parallel: false,
            ..FitOptions::default()
        },
    };
    let fit = fit_trial_pooled(&groups, None, &opts, &mut ()).unwrap();
    (data.iter().map(|d| d.0).sum(), fit.estimate.samples)
}

fn bench(c: &mut Criterion) {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let (states, samples) = one.install(|| pooled(Search::Fixed(1.2)));
    eprintln!("pooled fit: {states} states, {samples} samples");
    let mut g = c.benchmark_group("real_pooled_path_fit");
    g.sample_size(10);
    g.bench_function("preview 1.2 s, 1 thread", |b| {
        b.iter(|| one.install(|| pooled(Search::Fixed(1.2))))
    });
    g.bench_function("previews 0.6..1.2 s, 1 thread", |b| {
        b.iter(|| one.install(|| pooled(Search::paper_previews())))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
