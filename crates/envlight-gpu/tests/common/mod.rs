//! The GPU tests' one adapter policy: run on whatever adapter wgpu finds; without one print a
//! loud SKIPPED line, unless `ENVLIGHT_REQUIRE_GPU=1` (set by `test.sh` once it has installed
//! Mesa's drivers), which makes a missing adapter a failure.

use envlight_gpu::{GpuContext, GpuOptions};
use std::sync::OnceLock;

/// The shared context, or `None` (after a loud message) where there is no adapter.
pub fn context() -> Option<&'static GpuContext> {
    static CTX: OnceLock<Option<GpuContext>> = OnceLock::new();
    CTX.get_or_init(|| match GpuContext::new(&GpuOptions::default()) {
        Ok(c) => {
            eprintln!("GPU tests on {} — {}", c.report.headline(), c.report.reason);
            Some(c)
        }
        Err(e) => {
            if std::env::var("ENVLIGHT_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("ENVLIGHT_REQUIRE_GPU=1 but {e}");
            }
            eprintln!("\n*** SKIPPED: GPU tests did not run: {e} ***\n");
            None
        }
    })
    .as_ref()
}
