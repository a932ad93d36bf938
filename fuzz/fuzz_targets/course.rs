//! Course JSON (`--course`): `Course::from_json`, what `Course::load` parses a file with,
//! then the queries every command makes of a course.
#![no_main]
use libfuzzer_sys::fuzz_target;
use riskfield_model::Course;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = Course::from_json(text, Path::new("course.json")) {
        let [x, y] = c.centerline()[0];
        let _ = c.nearest(x + 1.0, y - 1.0);
        let _ = c.station(x, y);
        let _ = c.point_at(0.5 * c.length());
        let _ = c.obstacle_stations();
        let _ = c.next_obstacle_after(0.0);
    }
});
