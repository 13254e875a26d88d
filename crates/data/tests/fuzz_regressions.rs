//! Inputs the fuzz targets (`fuzz/`, docs/fuzzing.md) found to crash a reader, each now a
//! typed error.

use std::io::BufReader;

use monoba_data::video::{read_ppm, MAX_FRAME_BYTES};

/// Found by `data_ppm`: a 64032 x 6964032 header (1.3 TB of pixels) on a 29-byte stream made
/// the reader allocate the whole frame before reading it (an abort).
#[test]
fn a_ppm_header_larger_than_any_frame_is_refused_before_allocating() {
    let stream = b"P6\n64032\n6964032\n255\nF\xff\n6403\xff";
    let msg = read_ppm(&mut BufReader::new(&stream[..])).unwrap_err();
    assert!(
        msg.contains("64032x6964032") && msg.contains(&MAX_FRAME_BYTES.to_string()),
        "{msg}"
    );
}

/// Within the limit, a header that lies about its size allocates only what the stream holds.
#[test]
fn a_ppm_frame_cut_short_says_how_much_arrived() {
    let mut stream = b"P6\n8192 8192\n255\n".to_vec();
    stream.extend_from_slice(&[7; 10]);
    let msg = read_ppm(&mut BufReader::new(&stream[..])).unwrap_err();
    assert!(
        msg.contains("cut short") && msg.contains("10 of the 201326592 bytes"),
        "{msg}"
    );
}
