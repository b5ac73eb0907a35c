//! Sets an rpath to libtorch on this crate's binary and tests (see ../nets/build/rpath.rs):
//! the checkpoint target links seg-nets, hence libtorch.

include!("../nets/build/rpath.rs");

fn main() {
    if let Err(e) = emit_torch_rpath() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
