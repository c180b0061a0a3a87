//! Found by the `map_exr` fuzz target (issue 16): a 1.4 kB EXR whose `tiles` attribute declares
//! tiles far larger than its image made the exr crate allocate 1 GB for one block. Tiles are held
//! to the image limits before the decoder runs.

use envlight_core::io::{read_map_bytes, Limits, ReadOptions};
use std::path::Path;

#[test]
fn huge_tiles_are_refused_before_decoding() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/bad/huge_tiles.exr");
    let bytes = std::fs::read(&p).unwrap();
    for limits in [
        Limits::default(),
        Limits {
            max_dimension: 4096,
            max_pixels: 1 << 22,
            max_file_bytes: 64 << 20,
        },
    ] {
        let opts = ReadOptions {
            limits,
            ..Default::default()
        };
        let msg = match read_map_bytes(&bytes, &p, &opts) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("the damaged file was read"),
        };
        // The limits refuse it (before: the decoder allocated, then failed on the data).
        assert!(
            msg.contains("huge_tiles.exr") && msg.contains("at most"),
            "{msg}"
        );
    }
}
