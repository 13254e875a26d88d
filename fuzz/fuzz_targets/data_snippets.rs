//! Fuzzes prepared snippet lists (`train.txt`, `val.txt`): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(snippets) = monoba_data::prepare::parse_snippets(Path::new("train.txt"), text) {
        for s in &snippets {
            let _ = s.to_line();
        }
    }
});
