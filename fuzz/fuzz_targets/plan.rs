//! A batch's `plan.json` (`population run --plan`, `population merge`, a resumed `--out`):
//! `shard::parse_plan`, the guarded reader `read_plan` streams the file through, with its id
//! checks.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = riskfield_cosim::shard::parse_plan(data, Path::new("plan.json"));
});
