//! Wall-clock timing that also works on wasm32-unknown-unknown, which has no clock (`Instant::now`
//! panics there): timings are then reported as 0.

/// Measures elapsed seconds from its creation.
#[derive(Clone, Copy, Debug)]
pub struct Stopwatch(
    #[cfg(not(all(target_arch = "wasm32", target_os = "unknown")))] std::time::Instant,
);

impl Stopwatch {
    /// Starts now.
    pub fn start() -> Stopwatch {
        Stopwatch(
            #[cfg(not(all(target_arch = "wasm32", target_os = "unknown")))]
            std::time::Instant::now(),
        )
    }

    /// Seconds since [`Stopwatch::start`] (0 where there is no clock).
    pub fn seconds(&self) -> f64 {
        #[cfg(not(all(target_arch = "wasm32", target_os = "unknown")))]
        {
            self.0.elapsed().as_secs_f64()
        }
        #[cfg(all(target_arch = "wasm32", target_os = "unknown"))]
        {
            0.0
        }
    }
}
