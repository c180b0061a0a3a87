//! Browser helpers: a timer to yield to the event loop while wgpu's GL back end is polled.

use wasm_bindgen::prelude::*;

#[wasm_bindgen]
extern "C" {
    // The global setTimeout exists in windows and workers alike.
    #[wasm_bindgen(js_name = setTimeout)]
    fn set_timeout(cb: &js_sys::Function, ms: i32) -> JsValue;
}

/// Resolves after about `ms` milliseconds.
pub(crate) async fn sleep_ms(ms: i32) {
    let p = js_sys::Promise::new(&mut |resolve, _| {
        let _ = set_timeout(&resolve, ms);
    });
    let _ = wasm_bindgen_futures::JsFuture::from(p).await;
}
