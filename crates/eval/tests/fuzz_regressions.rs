//! Inputs the fuzz targets found (fuzz/, docs/fuzzing.md), each refused with an error.

use std::path::Path;

#[test]
fn an_npz_entry_named_without_npy_is_checked_before_its_header_is_allocated() {
    // From `eval_npz`: an archive whose one entry is named without `.npy`. The checking pass
    // looked for `<name>.npy` only and skipped it; the array reader opened `<name>` and
    // allocated the 4 GB header length it declares.
    let bytes = include_bytes!("data/eval_npz-oom-2801475e.npz");
    let err = monoba_eval::arrays::parse_maps(Path::new("gt.npz"), bytes)
        .expect_err("a damaged archive is an error")
        .to_string();
    // Refused by the check (naming the entry), not by the array reader after allocating.
    assert!(err.contains("gt.npz") && err.contains("header of"), "{err}");
}
