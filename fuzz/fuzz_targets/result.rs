//! A driver's result file (`OUT/drivers/<id>.json`, read on resume and by `population merge`):
//! `batch::parse_result`, then the summary that merges it.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(r) = riskfield_cosim::batch::parse_result(text, Path::new("d00000.json")) {
        let _ = riskfield_cosim::batch::aggregate(std::slice::from_ref(&r));
    }
});
