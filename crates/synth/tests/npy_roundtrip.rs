//! Property test: the synthetic world's `.npy` writer and reader are inverse, bit for bit.

use std::path::Path;

use monoba_synth::npy::{f32_2d_bytes, parse_f32_2d};
use proptest::prelude::*;

proptest! {
    #[test]
    fn f32_arrays_read_back_bit_for_bit(
        (h, w, bits) in (0usize..9, 0usize..9)
            .prop_flat_map(|(h, w)| (Just(h), Just(w), prop::collection::vec(any::<u32>(), h * w))),
    ) {
        let data: Vec<f32> = bits.iter().map(|&b| f32::from_bits(b)).collect();
        let bytes = f32_2d_bytes(h, w, &data);
        let (h2, w2, back) = parse_f32_2d(Path::new("d.npy"), &bytes).unwrap();
        prop_assert_eq!((h2, w2), (h, w));
        let back: Vec<u32> = back.iter().map(|v| v.to_bits()).collect();
        prop_assert_eq!(back, bits);
    }
}
