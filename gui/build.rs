//! Generates the `horizon_nav.v1` Rust types from the one shared schema,
//! `device/proto/horizon_nav/v1/messages.proto`, with prost. The `.proto` is parsed by
//! protox (pure Rust), so the build needs no `protoc` on the machine.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    let include = manifest.join("../device/proto");
    let proto = include.join("horizon_nav/v1/messages.proto");
    println!("cargo:rerun-if-changed={}", proto.display());
    println!("cargo:rerun-if-changed=build.rs");
    let descriptors = protox::compile([&proto], [&include])?;
    prost_build::Config::new().compile_fds(descriptors)?;
    Ok(())
}
