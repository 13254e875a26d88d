//! Fuzzes split lists in both grammars: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

use monoba_kitti::splits::SplitList;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(list) = SplitList::parse(Path::new("test_files.txt"), text) {
        for e in &list.entries {
            let _ = e.to_monodepth2_line();
            let _ = e
                .drive_in(Path::new("kitti"))
                .image(e.side.camera(), e.frame);
        }
    }
});
