//! Targets that fail on purpose, for the engine's own tests (hidden: they run only when
//! named, e.g. `seg-fuzz run selftest-panic`).

// Each has a target's signature (`seeds`, `RunFn`), whether it needs it or not.
#![allow(clippy::unnecessary_wraps)]

use super::{Env, Target, no_dict};
use crate::engine::{InputKind, Outcome};

fn seeds(_: &Env) -> Result<Vec<Vec<u8>>, String> {
    Ok(vec![b"FUZZ-seed-0123456789".to_vec()])
}

/// Panics when the input starts with `FUZZ` and holds the LE `u32` `0xffff_ffff`
/// anywhere: the interesting-value mutations find it within a few thousand inputs.
fn panics(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    assert!(
        !(data.starts_with(b"FUZZ") && data.windows(4).any(|w| w == [0xff; 4])),
        "selftest: found the byte pattern"
    );
    out.count("len", data.len());
    Ok(())
}

/// The oracle fails when the input is shorter than 4 bytes.
fn oracle(data: &[u8], out: &mut Outcome) -> Result<(), String> {
    out.count("len", data.len());
    if data.len() < 4 { Err(format!("selftest: input of {} bytes is too short", data.len())) } else { Ok(()) }
}

/// Allocates 2 GiB on every input (as capacity: the allocator refuses it unseen).
fn alloc_big(data: &[u8], _: &mut Outcome) -> Result<(), String> {
    let v: Vec<u8> = Vec::with_capacity((2usize << 30) + data.len());
    std::hint::black_box(&v);
    Ok(())
}

/// Keeps three 400 MiB capacities alive at once: each request is under the limit, their
/// sum is not.
fn alloc_sum(data: &[u8], _: &mut Outcome) -> Result<(), String> {
    let v: Vec<Vec<u8>> = (0..3).map(|_| Vec::with_capacity((400usize << 20) + data.len())).collect();
    std::hint::black_box(&v);
    Ok(())
}

/// Sleeps 30 s when the input holds a `H` (the seed does not; mutants soon do).
fn hangs(data: &[u8], _: &mut Outcome) -> Result<(), String> {
    if data.contains(&b'H') {
        std::thread::sleep(std::time::Duration::from_secs(30));
    }
    Ok(())
}

macro_rules! selftest {
    ($name:literal, $about:literal, $run:expr) => {
        Target {
            name: $name,
            about: $about,
            kind: InputKind::Binary,
            hidden: true,
            max_len: 64,
            seeds,
            dict: no_dict,
            run: $run,
            mutate: None,
        }
    };
}

/// The engine's test targets.
pub static TARGETS: [Target; 5] = [
    selftest!("selftest-panic", "panics on a byte pattern (engine test)", panics),
    selftest!("selftest-oracle", "its oracle fails on inputs under 4 bytes (engine test)", oracle),
    selftest!("selftest-alloc", "allocates 2 GiB (engine test)", alloc_big),
    selftest!("selftest-alloc-sum", "holds 3 x 400 MiB at once (engine test)", alloc_sum),
    selftest!("selftest-hang", "sleeps 30 s on inputs with an H (engine test)", hangs),
];
