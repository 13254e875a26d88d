//! Fuzzes a prepared folder's `prepare.json` (`dataset::prepared_shape`): any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::sync::OnceLock;

use monoba_data::prepare::MARKER_FILE;

fn folder() -> &'static tempfile::TempDir {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let shm = std::path::Path::new("/dev/shm");
        if shm.is_dir() {
            tempfile::tempdir_in(shm)
        } else {
            tempfile::tempdir()
        }
        .expect("a temporary folder")
    })
}

fuzz_target!(|data: &[u8]| {
    let dir = folder().path();
    std::fs::write(dir.join(MARKER_FILE), data).expect("write prepare.json");
    let _ = monoba_train::dataset::prepared_shape(dir);
});
