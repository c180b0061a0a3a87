//! Found by the `map_jpeg` fuzz target (issue 16): a corrupt JPEG on which zune-jpeg 0.5.15 (under
//! the image crate) panics in its AVX2 IDCT. The reader turns a decoder panic into a decode error
//! that names the file, so the CLI exits with a message instead of a panic.

use envlight_core::io::{read_map_bytes, ReadOptions};
use std::path::Path;

#[test]
fn a_panicking_decoder_is_a_decode_error() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/bad/zune_idct_panic.jpg");
    let bytes = std::fs::read(&p).unwrap();
    // Reaching the next line at all is the test: an uncaught panic would fail it.
    let r = read_map_bytes(&bytes, &p, &ReadOptions::default());
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // The decoder's AVX2 path is the one that panics: here it must be an error.
        let msg = match r {
            Err(e) => e.to_string(),
            Ok(_) => panic!("the corrupt JPEG was read"),
        };
        assert!(msg.contains("zune_idct_panic.jpg"), "{msg}");
    }
}
