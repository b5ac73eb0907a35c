//! The `seg-sim render` picture: one scenario's initial state with everything a person
//! needs to check a world by eye.

use crate::render::{TopView, EV, OV};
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
