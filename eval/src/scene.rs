//! The `seg-sim render` picture: one scenario's initial state with everything a person
//! needs to check a world by eye.

use crate::render::{EV, OV, TopView};
use seg_lidar::{Lidar, Scan};
use seg_world::{Env, Pose2};

/// Draws the scenario loaded in `env` (at its current state) with the EV's lidar scan.
pub fn draw_scenario(env: &Env, scan: &Scan, px_per_m: f32) -> anyhow::Result<TopView> {
    let mut v = TopView::new(env.lot(), px_per_m)?;
    v.lot(env.world());
    v.region(&env.lot().ev_start_region(), EV);
    v.region(&env.lot().ov_start_region(), OV);
    let sc = env.scenario();
    v.hatched(&env.lot().slot(sc.ev_slot)?.area(), EV);
    if let Some(s) = sc.ov_slot {
        v.hatched(&env.lot().slot(s)?.area(), OV);
    }
    draw_beams(&mut v, &env.ev_center(), scan);
    v.car(&env.ev_footprint(), EV, [120, 20, 20, 255]);
    if let Some(fp) = env.ov_footprint() {
        v.car(&fp, OV, [15, 60, 100, 255]);
    }
    let ov = sc.ov_slot.map_or_else(|| "NO OV".to_string(), |s| format!("OV -> S{s}"));
    v.caption(&format!(
        "TYPE {}   EV -> S{}   {}   SEED {}   LIDAR {} BEAMS",
        sc.task_type.as_str(),
        sc.ev_slot,
        ov,
        sc.seed,
        scan.beams()
    ));
    Ok(v)
}

/// Lidar rays as faint lines and their hits as dots.
pub fn draw_beams(v: &mut TopView, origin: &Pose2, scan: &Scan) {
    for i in 0..scan.beams() {
        let a = f64::from(scan.beam_angle_rad(i));
        let r = f64::from(scan.ranges_m[i]);
        let end = origin.transform_point([r * a.cos(), r * a.sin()]);
        let o = [origin.x_m, origin.y_m];
        v.stroke(&[o, end], [255, 140, 0, 40], 0.8, false);
        if scan.is_hit(i) {
            v.dot(end, 2.0, [255, 110, 0, 255]);
        }
    }
}

/// Scans the EV's surroundings in `env`'s current state.
pub fn scan_env(lidar: &Lidar, env: &Env) -> Scan {
    let others: Vec<_> = env.ov_footprint().into_iter().collect();
    lidar.scan(env.world(), &env.ev_center(), &others)
}

/// One top-view PNG per episode into `dir` (created): `[{prefix}_]type-{t}_S{slot}_ep{index}_{outcome}.png`
/// (`seg-sim rollout --render-dir`, `seg-policy eval --render-dir` with the method as
/// prefix). Returns the files written.
pub fn render_episodes(
    dir: &std::path::Path,
    prefix: Option<&str>,
    cfg: &seg_world::EnvConfig,
    records: &[crate::rollout::EpisodeRecord],
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    use anyhow::Context;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut out = Vec::with_capacity(records.len());
    for r in records {
        let view = draw_episode(cfg, r, 20.0)?;
        let name = format!(
            "{}type-{}_S{:02}_ep{:03}_{}.png",
            prefix.map(|p| format!("{p}_")).unwrap_or_default(),
            r.spec.task_type,
            r.spec.slot,
            r.spec.index,
            r.result.outcome.as_str()
        );
        let path = dir.join(name);
        view.save_png(&path)?;
        out.push(path);
    }
    Ok(out)
}

/// Draws a finished episode: the lot, targets, the EV's (and OV's) trajectory coloured by
/// speed, the EV's planned paths (the first solid, replans dashed), start and final poses.
pub fn draw_episode(
    cfg: &seg_world::EnvConfig,
    rec: &crate::rollout::EpisodeRecord,
    px_per_m: f32,
) -> anyhow::Result<TopView> {
    use crate::render::speed_color;
    let env = Env::with_scenario(cfg.clone(), &rec.scenario)?;
    let params = &cfg.vehicle;
    let mut v = TopView::new(env.lot(), px_per_m)?;
    v.lot(env.world());
    let sc = &rec.scenario;
    v.hatched(&env.lot().slot(sc.ev_slot)?.area(), EV);
    if let Some(s) = sc.ov_slot {
        v.hatched(&env.lot().slot(s)?.area(), OV);
    }
    // Start poses as outlines.
    v.stroke(&params.footprint(&sc.ev_start).corners(), EV, 1.5, true);
    if let Some(p) = sc.ov_start {
        v.stroke(&params.footprint(&p).corners(), OV, 1.5, true);
    }
    for (i, path) in rec.ev_paths.iter().enumerate() {
        let pts: Vec<[f64; 2]> = path.points.iter().map(|p| [p.pose.x_m, p.pose.y_m]).collect();
        if i == 0 {
            v.stroke(&pts, [60, 60, 60, 200], 1.5, false);
        } else {
            v.stroke_dashed(&pts, [60, 60, 60, 160], 1.2, 0.5);
        }
    }
    let vmax = params.max_speed_mps;
    let center = |s: &seg_world::VehicleState| s.pose.advanced(params.center_offset_m());
    for w in rec.ticks.windows(2) {
        if let (Some(a), Some(b)) = (w[0].ov, w[1].ov) {
            let (p, q) = (center(&a), center(&b));
            v.stroke(&[[p.x_m, p.y_m], [q.x_m, q.y_m]], [31, 119, 180, 160], 2.0, false);
        }
        let (p, q) = (center(&w[0].ev), center(&w[1].ev));
        v.stroke(&[[p.x_m, p.y_m], [q.x_m, q.y_m]], speed_color(w[0].ev.speed_mps, vmax), 3.0, false);
    }
    // Key frames every 5 s.
    for t in rec.ticks.iter().step_by(50).skip(1) {
        v.stroke(&params.footprint(&t.ev.pose).corners(), [214, 39, 40, 120], 1.0, true);
    }
    v.car(&params.footprint(&rec.ev_final.pose), EV, [120, 20, 20, 255]);
    if let Some(ov) = rec.ov_final {
        v.car(&params.footprint(&ov.pose), OV, [15, 60, 100, 255]);
    }
    let r = &rec.result;
    v.caption(&format!(
        "TYPE {}  S{}  SEED {}  {}  T {:.1} S  POS ERR {:.2} M  YAW ERR {:.1} DEG  PLANS {}",
        sc.task_type.as_str(),
        sc.ev_slot,
        sc.seed,
        r.outcome.as_str().to_uppercase(),
        r.duration_s,
        r.position_error_m,
        r.yaw_error_deg,
        rec.ev_paths.len()
    ));
    Ok(v)
}
