//! Fuzzes training config JSON (`TrainConfig`, current and flat 0.1 files): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use monoba_train::TrainConfig;

fuzz_target!(|data: &[u8]| {
    // `TrainConfig::read` = read to a string, `from_json`, `validate`.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = TrainConfig::from_json(text) {
        let _ = config.validate();
        let _ = config.to_json();
    }
});
