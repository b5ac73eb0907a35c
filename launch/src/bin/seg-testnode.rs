//! seg-testnode: a scriptable stand-in node for the launcher's tests.
//!
//! It accepts the common node flags (`--namespace`, `--zenoh-config`, `--params`,
//! `--remap`, each taking a value) anywhere, then runs its actions in order:
//!
//! - `--print TEXT` / `--eprint TEXT`: a line on stdout / stderr
//! - `--print-env VAR`: `VAR=value` on stdout
//! - `--sleep SECS`: sleep (ends early on SIGINT/SIGTERM unless they are ignored)
//! - `--wait-for FILE`: wait (at most 30 s) until FILE exists, e.g. another node's
//!   `--pid-file`, which is written after that node installed its signal handlers
//! - `--exit CODE`: exit now with CODE
//! - `--ignore-sigint`: from now on SIGINT and SIGTERM do nothing
//! - `--record FILE`: write every argument it got, one per line, to FILE
//! - `--append FILE TEXT`: append a line to FILE (count starts across restarts)
//! - `--on-stop-append FILE TEXT`: when stopping on a signal, append a line to FILE
//! - `--fail-first N FILE`: exit 1 while FILE has fewer than N lines, appending one line
//!   each time (fails N times, then goes on)
//! - `--pid-file FILE`: write its pid to FILE
//! - `--grandchild FILE`: start a child of its own (this binary, sleeping 60 s) in its
//!   process group and write the child's pid to FILE
//!
//! After the actions it exits 0. A SIGINT/SIGTERM that is not ignored prints
//! `testnode: stopping on signal` and exits 0 (a clean node shutdown), or with the code
//! given by `--exit-on-signal CODE`.

use std::io::Write;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("testnode: {e}");
            ExitCode::from(99)
        }
    }
}

fn run() -> Result<ExitCode, String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let signalled = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, signalled.clone()).map_err(|e| e.to_string())?;
    }
    let mut ignore = false;
    let mut exit_on_signal: u8 = 0;
    let mut on_stop: Option<(String, String)> = None;
    let stop = |ignore: bool, code: u8, on_stop: &Option<(String, String)>| {
        if !ignore && signalled.load(Ordering::SeqCst) {
            println!("testnode: stopping on signal");
            if let Some((path, text)) = on_stop {
                append(path, text)?;
            }
            Ok(Some(ExitCode::from(code)))
        } else {
            Ok::<_, String>(None)
        }
    };
    let mut i = 0;
    let next = |i: &mut usize| -> Result<String, String> {
        *i += 1;
        args.get(*i).cloned().ok_or_else(|| format!("{} needs a value", args[*i - 1]))
    };
    while i < args.len() {
        let flag = args[i].clone();
        match flag.as_str() {
            "--namespace" | "--zenoh-config" | "--params" | "--remap" => {
                next(&mut i)?;
            }
            "--print" => println!("{}", next(&mut i)?),
            "--eprint" => eprintln!("{}", next(&mut i)?),
            "--print-env" => {
                let var = next(&mut i)?;
                println!("{var}={}", std::env::var(&var).unwrap_or_default());
            }
            "--sleep" => {
                let secs: f64 = next(&mut i)?.parse().map_err(|e| format!("--sleep: {e}"))?;
                let end = Instant::now() + Duration::from_secs_f64(secs);
                while Instant::now() < end {
                    if let Some(code) = stop(ignore, exit_on_signal, &on_stop)? {
                        return Ok(code);
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
            "--wait-for" => {
                let path = next(&mut i)?;
                let end = Instant::now() + Duration::from_secs(30);
                while !std::path::Path::new(&path).exists() {
                    if Instant::now() > end {
                        return Err(format!("--wait-for {path}: timed out"));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
            "--exit" => {
                let code: u8 = next(&mut i)?.parse().map_err(|e| format!("--exit: {e}"))?;
                return Ok(ExitCode::from(code));
            }
            "--exit-on-signal" => {
                exit_on_signal = next(&mut i)?.parse().map_err(|e| format!("--exit-on-signal: {e}"))?;
            }
            "--ignore-sigint" => ignore = true,
            "--record" => {
                let path = next(&mut i)?;
                let all: Vec<String> = std::env::args().skip(1).collect();
                std::fs::write(&path, all.join("\n") + "\n").map_err(|e| format!("{path}: {e}"))?;
            }
            "--append" => {
                let path = next(&mut i)?;
                let text = next(&mut i)?;
                append(&path, &text)?;
            }
            "--on-stop-append" => {
                let path = next(&mut i)?;
                on_stop = Some((path, next(&mut i)?));
            }
            "--fail-first" => {
                let n: usize = next(&mut i)?.parse().map_err(|e| format!("--fail-first: {e}"))?;
                let path = next(&mut i)?;
                let seen = std::fs::read_to_string(&path).map_or(0, |s| s.lines().count());
                if seen < n {
                    append(&path, "fail")?;
                    eprintln!("testnode: failing on purpose ({} of {n})", seen + 1);
                    return Ok(ExitCode::from(1));
                }
            }
            "--pid-file" => {
                let path = next(&mut i)?;
                std::fs::write(&path, std::process::id().to_string()).map_err(|e| format!("{path}: {e}"))?;
            }
            "--grandchild" => {
                let path = next(&mut i)?;
                let exe = std::env::current_exe().map_err(|e| e.to_string())?;
                let child = std::process::Command::new(exe)
                    .args(["--ignore-sigint", "--sleep", "60"])
                    .spawn()
                    .map_err(|e| format!("grandchild: {e}"))?;
                std::fs::write(&path, child.id().to_string()).map_err(|e| format!("{path}: {e}"))?;
            }
            other => return Err(format!("unknown argument `{other}`")),
        }
        i += 1;
    }
    Ok(ExitCode::SUCCESS)
}

fn append(path: &str, text: &str) -> Result<(), String> {
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| format!("{path}: {e}"))?;
    writeln!(f, "{text}").map_err(|e| format!("{path}: {e}"))
}
