//! Diagnostic: a checkpoint's policy on every state of a data set, written as raw
//! little-endian f32 `[N, 3]` (continuous action before the grid projection), so that
//! its agreement with the data can be broken down by task type, speed, phase, ...
//!
//! `cargo run --profile dev -p seg-train --example probe_policy -- CKPT DATA OUT.f32`

use anyhow::Context;
use seg_nets::Policy;
use seg_train::data::Dataset;
use std::io::Write;
use std::path::PathBuf;
use tch::{Device, Kind, Tensor};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, data, out] = args.as_slice() else {
        anyhow::bail!("usage: probe_policy CKPT DATA OUT.f32");
    };
    let policy = Policy::load(&PathBuf::from(ckpt), Device::Cpu).with_context(|| format!("loading {ckpt}"))?;
    let ds = Dataset::load(&PathBuf::from(data)).with_context(|| format!("loading {data}"))?;
    let n = ds.len() as i64;
    let mut file = std::io::BufWriter::new(std::fs::File::create(out).with_context(|| format!("creating {out}"))?);
    let chunk = 2048;
    let mut start = 0;
    while start < n {
        let len = chunk.min(n - start);
        let idx = Tensor::arange_start(start, start + len, (Kind::Int64, Device::Cpu));
        let (obs, _) = ds.observations(&idx);
        let a = tch::no_grad(|| policy.act(&obs))?;
        let v: Vec<f32> = Vec::<f32>::try_from(a.reshape([-1]))?;
        for x in v {
            file.write_all(&x.to_le_bytes())?;
        }
        start += len;
    }
    file.flush()?;
    eprintln!("{n} states -> {out}");
    Ok(())
}
