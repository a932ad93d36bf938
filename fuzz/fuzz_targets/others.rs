//! Road users CSV (`--others`): `Traffic::read_from`, which `Traffic::load` calls on the
//! file, then the scene at a few times (the interpolation every decision uses).
#![no_main]
use libfuzzer_sys::fuzz_target;
use riskfield_model::{Scene, Traffic};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(t) = Traffic::read_from(data, Path::new("others.csv")) {
        let mut scene = Scene::new();
        let times: Vec<f64> = t
            .tracks()
            .iter()
            .take(4)
            .filter_map(|tr| tr.at(0.0).map(|_| 0.0))
            .collect();
        for time in times.into_iter().chain([-1.0, 0.0, 0.05, 1e9]) {
            t.scene_at(time, None, &mut scene);
        }
    }
});
