//! Wall-clock timing of the estimator's stages.

/// Wall clock; on wasm32 `std::time::Instant` panics, so it reads the page's
/// `performance.now()` through `web-time`.
#[derive(Clone, Copy)]
pub(crate) struct Clock(Instant);

#[cfg(not(target_arch = "wasm32"))]
use std::time::Instant;
#[cfg(target_arch = "wasm32")]
use web_time::Instant;

impl Clock {
    pub(crate) fn start() -> Self {
        Clock(Instant::now())
    }

    pub(crate) fn ms(&self) -> f64 {
        self.0.elapsed().as_secs_f64() * 1e3
    }
}
