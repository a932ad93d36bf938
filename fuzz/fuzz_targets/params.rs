//! Drivers CSV and fit JSON as driver parameters (`sumo run --drivers`, `population
//! --distribution FILE`): `parse_param_rows`, which `read_param_rows` calls on the file's
//! text (JSON when it starts with `[` or `{`, else CSV).
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = riskfield_cosim::population::parse_param_rows(text, Path::new("drivers.csv"));
});
