//! SUMO statistic output (`statistic.xml` of a run): `parse_statistics`, which
//! `read_statistics` calls on the file's text.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = riskfield_cosim::statistic::parse_statistics(text);
});
