//! Fuzzes frame-timestamp files (`times.txt`, read by `odometry --times`): any bytes give
//! increasing finite times or a typed error naming the line.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(times) = monoba_eval::pose::parse_times(Path::new("times.txt"), text) {
        assert!(times.iter().all(|t| t.is_finite()));
        assert!(times.windows(2).all(|w| w[0] < w[1]));
    }
});
