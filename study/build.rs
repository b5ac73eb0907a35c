//! Sets an rpath to libtorch on this crate's tests and benches and binaries (see ../nets/build/rpath.rs).

include!("../nets/build/rpath.rs");

fn main() {
    if let Err(e) = emit_torch_rpath() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
