//! Shared by the fuzz targets: an allocator that aborts on any single allocation above
//! [`MAX_ALLOC`] (libFuzzer then saves the input as a crash: an allocation sized by file contents
//! that a limit should have stopped), and tight read limits so that honest large files stay small.

use std::alloc::{GlobalAlloc, Layout, System};

/// Largest single allocation a parser may make on fuzzed input (the read limits below allow
/// 2²² pixels, 48 MiB as RGB f32, plus decoder copies).
pub const MAX_ALLOC: usize = 512 << 20;

/// [`System`] with the [`MAX_ALLOC`] cap.
pub struct Capped;

unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        check(l.size());
        System.alloc(l)
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        check(l.size());
        System.alloc_zeroed(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        check(new);
        System.realloc(p, l, new)
    }
}

fn check(size: usize) {
    if size > MAX_ALLOC {
        // The backtrace's own allocations are small, so this does not recurse.
        eprintln!(
            "envlight-fuzz: allocation of {size} bytes above MAX_ALLOC (sized by file contents?)\n{}",
            std::backtrace::Backtrace::force_capture()
        );
        std::process::abort();
    }
}

/// Read limits for fuzzing: 4096 per side, 2²² pixels, 64 MiB files.
pub fn limits() -> envlight_core::io::Limits {
    envlight_core::io::Limits {
        max_dimension: 4096,
        max_pixels: 1 << 22,
        max_file_bytes: 64 << 20,
    }
}

/// Reads a map with [`limits`]; the result is used so nothing is optimised away.
///
/// envlight_core catches a panic inside the third-party image decoders (a zune-jpeg bug) and
/// returns a decode error; libfuzzer-sys's panic hook would abort even on that caught panic, so it
/// is replaced by one that only prints. A panic nobody catches still aborts: libfuzzer-sys checks
/// the input's `catch_unwind` result and aborts itself.
pub fn read_map(data: &[u8], name: &str) {
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| std::panic::set_hook(Box::new(|info| eprintln!("{info}"))));
    let opts = envlight_core::io::ReadOptions {
        limits: limits(),
        ..Default::default()
    };
    if let Ok(l) = envlight_core::io::read_map_bytes(data, std::path::Path::new(name), &opts) {
        std::hint::black_box(l.map.data().len());
    }
}
