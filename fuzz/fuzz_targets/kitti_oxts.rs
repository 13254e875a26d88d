//! Fuzzes oxts packets and the pose chain built from them: any bytes give `Ok` or a typed error, never a panic,
//! an abort, an unbounded allocation or a hang.

#![no_main]

use libfuzzer_sys::fuzz_target;

use std::path::Path;

use monoba_kitti::oxts::{world_from_imu, OxtsPacket};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // One packet a line, as a drive's oxts/data/*.txt files hold them one a file.
    let packets: Vec<OxtsPacket> = text
        .split('\n')
        .filter_map(|line| OxtsPacket::parse(Path::new("0000000000.txt"), line).ok())
        .collect();
    let _ = world_from_imu(&packets);
});
