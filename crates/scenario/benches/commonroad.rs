//! Criterion benchmark of the CommonRoad reader (issue 15: a 1 MB file in at most 50 ms):
//! the shipped 2020a US-101 file (608 KB) as it is, and grown past 1 MB by repeating its
//! dynamic obstacles under new ids.
//!
//! `cargo bench -p riskfield-scenario --bench commonroad`

use criterion::{criterion_group, criterion_main, Criterion};
use riskfield_scenario::commonroad::read;
use std::path::PathBuf;

fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/commonroad")
        .join(name)
}

/// The US-101 2020a file with its dynamic obstacles repeated until it passes 1 MB.
fn one_megabyte(dir: &std::path::Path) -> PathBuf {
    let text = std::fs::read_to_string(shipped("USA_US101-4_1_T-1.xml")).unwrap();
    let (a, b) = (
        text.find("<dynamicObstacle").unwrap(),
        text.rfind("</dynamicObstacle>").unwrap() + "</dynamicObstacle>".len(),
    );
    let block = &text[a..b];
    let mut out = text[..b].to_string();
    let mut k = 1;
    while out.len() + text.len() - b < 1 << 20 {
        out.push('\n');
        out.push_str(&block.replace(
            "<dynamicObstacle id=\"",
            &format!("<dynamicObstacle id=\"{k}0"),
        ));
        k += 1;
    }
    out.push_str(&text[b..]);
    let p = dir.join("big.xml");
    std::fs::write(&p, out).unwrap();
    p
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let big = one_megabyte(dir.path());
    let size = std::fs::metadata(&big).unwrap().len();
    let n = read(&big).unwrap().vehicle_states();
    eprintln!("grown file: {size} bytes, {n} vehicle states");
    let mut g = c.benchmark_group("commonroad_read");
    g.bench_function("US101-4 (608 KB)", |b| {
        b.iter(|| read(&shipped("USA_US101-4_1_T-1.xml")).unwrap())
    });
    g.bench_function(format!("grown to {} KB", size / 1024), |b| {
        b.iter(|| read(&big).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
