//! fit.json as `riskfield params-table` reads it: `parse_fit_file`, then the table of
//! quantiles over its fits, in Markdown and CSV.
#![no_main]
use libfuzzer_sys::fuzz_target;
use riskfield_fit::report::{fits_in, parse_fit_file, weight_names_in, ParamsTable};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(v) = parse_fit_file(text, Path::new("fit.json")) {
        let names = weight_names_in(&v);
        for segments in [false, true] {
            let fits = fits_in(&v, &names, segments);
            let t = ParamsTable::new(&names, &fits, &[0.05, 0.5, 0.95]);
            let _ = (t.to_markdown(), t.to_csv());
        }
    }
});
