//! envlight-wasm: what the web app calls, compiled to wasm32 and bound with wasm-bindgen
//! (`web/build-wasm.sh`). Maps cross the boundary as interleaved linear RGB `Float32Array`s with
//! their layout and size; files as bytes. The GPU convolution is `envlight-gpu`'s, driving WebGPU or
//! WebGL2 (wgpu's GL back end); the CPU one is `envlight-convolve`'s (single-threaded in the
//! browser: run it in a worker).
//!
//! Everything except the bindings is plain Rust in [`core`], so it is tested natively.

#![warn(missing_docs)]

pub mod core;

#[cfg(target_arch = "wasm32")]
mod bindings;

pub mod engine;
pub mod split;
