//! Inputs the fuzz targets (`fuzz/`, docs/fuzzing.md) found to crash a reader, each now a
//! typed error.

use std::path::Path;

use monoba_kitti::oxts::{parse_timestamp, parse_timestamps};
use monoba_kitti::KittiError;

/// Found by `kitti_timestamps`: a 15-digit year overflowed `days_from_civil`'s i64 arithmetic
/// (a panic in a debug build, a wrong time in a release one).
#[test]
fn a_timestamp_with_a_year_beyond_four_digits_is_a_bad_line() {
    let text = "2011-09-26 13:02:25.964389445\n201212043894411-09-27 1:3:02:25.964389445\n";
    let err = parse_timestamps(Path::new("timestamps.txt"), text).unwrap_err();
    assert!(matches!(&err, KittiError::BadLine { line: 2, .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("timestamps.txt:2") && msg.contains("201212043894411"),
        "{msg}"
    );
    assert_eq!(parse_timestamp("-1-01-01 00:00:00"), None);
    assert_eq!(parse_timestamp("2011-09-26 -1:00:00"), None);
    assert_eq!(
        parse_timestamp("9999-12-31 23:59:59"),
        Some(253_402_300_799.0)
    );
    assert_eq!(parse_timestamp("1970-01-01 00:00:00.5"), Some(0.5));
}
