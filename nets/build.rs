//! Sets an rpath to libtorch on this crate's tests and benches (see build/rpath.rs).

include!("build/rpath.rs");

fn main() {
    if let Err(e) = emit_torch_rpath() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
