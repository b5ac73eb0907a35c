//! Training curves as a PNG: one small line chart per metric over epochs (tiny-skia,
//! with seg-sim's built-in 5x7 bitmap font).

use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

/// One curve: its title and `(x, y)` points (x = epoch, stages concatenated).
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// Panel title.
    pub title: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// x where stage 2 begins (a vertical marker), if any.
    pub stage_break: Option<f64>,
}

const PANEL_W: u32 = 420;
const PANEL_H: u32 = 240;
const COLS: u32 = 3;
const MARGIN: f32 = 34.0;

/// Renders the curves into a PNG image (bytes).
pub fn render(curves: &[Curve]) -> Result<Vec<u8>, String> {
    let n = curves.len().max(1) as u32;
    let rows = n.div_ceil(COLS);
    let mut pm = Pixmap::new(PANEL_W * COLS.min(n), PANEL_H * rows).ok_or("empty canvas")?;
    pm.fill(Color::WHITE);
    for (i, c) in curves.iter().enumerate() {
        let (col, row) = (i as u32 % COLS, i as u32 / COLS);
        panel(&mut pm, (col * PANEL_W) as f32, (row * PANEL_H) as f32, c);
    }
    pm.encode_png().map_err(|e| e.to_string())
}

fn paint(rgb: [u8; 3]) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], 255);
    p.anti_alias = true;
    p
}

fn fmt(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e4).contains(&a) { format!("{v:.2e}") } else { format!("{v:.4}") }
}

fn panel(pm: &mut Pixmap, x0: f32, y0: f32, c: &Curve) {
    let (w, h) = (PANEL_W as f32, PANEL_H as f32);
    let (left, top, right, bottom) = (x0 + MARGIN + 30.0, y0 + MARGIN, x0 + w - 12.0, y0 + h - MARGIN);
    let grey = paint([120, 120, 120]);
    let frame = Stroke { width: 1.0, ..Stroke::default() };
    if let Some(r) = Rect::from_ltrb(left, top, right, bottom) {
        let path = PathBuilder::from_rect(r);
        pm.stroke_path(&path, &grey, &frame, Transform::identity(), None);
    }
    let last = c.points.last().map_or(String::new(), |p| format!(" = {}", fmt(p.1)));
    text(pm, x0 + 8.0, y0 + 8.0, &format!("{}{last}", c.title), 2, [20, 20, 20]);
    let pts: Vec<(f64, f64)> = c.points.iter().copied().filter(|p| p.1.is_finite()).collect();
    if pts.is_empty() {
        return;
    }
    let (mut xmin, mut xmax) = (pts[0].0, pts[0].0);
    let (mut ymin, mut ymax) = (pts[0].1, pts[0].1);
    for &(x, y) in &pts {
        xmin = xmin.min(x);
        xmax = xmax.max(x);
        ymin = ymin.min(y);
        ymax = ymax.max(y);
    }
    if xmax - xmin < 1e-12 {
        xmax = xmin + 1.0;
    }
    if ymax - ymin < 1e-12 {
        ymin -= 0.5;
        ymax += 0.5;
    }
    let sx = |x: f64| left + ((x - xmin) / (xmax - xmin)) as f32 * (right - left);
    let sy = |y: f64| bottom - ((y - ymin) / (ymax - ymin)) as f32 * (bottom - top);
    text(pm, x0 + 4.0, top - 2.0, &fmt(ymax), 1, [90, 90, 90]);
    text(pm, x0 + 4.0, bottom - 6.0, &fmt(ymin), 1, [90, 90, 90]);
    text(pm, left, bottom + 6.0, &format!("{xmin:.0}"), 1, [90, 90, 90]);
    text(pm, right - 30.0, bottom + 6.0, &format!("{xmax:.0} epochs"), 1, [90, 90, 90]);
    if let Some(b) = c.stage_break.filter(|b| (xmin..=xmax).contains(b)) {
        let mut pb = PathBuilder::new();
        pb.move_to(sx(b), top);
        pb.line_to(sx(b), bottom);
        if let Some(p) = pb.finish() {
            let dash =
                Stroke { width: 1.0, dash: tiny_skia::StrokeDash::new(vec![4.0, 4.0], 0.0), ..Stroke::default() };
            pm.stroke_path(&p, &paint([200, 120, 40]), &dash, Transform::identity(), None);
        }
    }
    let mut pb = PathBuilder::new();
    pb.move_to(sx(pts[0].0), sy(pts[0].1));
    for &(x, y) in &pts[1..] {
        pb.line_to(sx(x), sy(y));
    }
    let line = Stroke { width: 2.0, ..Stroke::default() };
    if let Some(p) = pb.finish() {
        pm.stroke_path(&p, &paint([30, 90, 200]), &line, Transform::identity(), None);
    }
    if pts.len() == 1
        && let Some(r) = Rect::from_xywh(sx(pts[0].0) - 2.0, sy(pts[0].1) - 2.0, 4.0, 4.0)
    {
        pm.fill_rect(r, &paint([30, 90, 200]), Transform::identity(), None);
    }
}

fn text(pm: &mut Pixmap, x: f32, y: f32, s: &str, scale: u32, rgb: [u8; 3]) {
    seg_eval::render::draw_text(pm, x, y, s, scale, [rgb[0], rgb[1], rgb[2], 255]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_png_with_panels() {
        let curves = vec![
            Curve {
                title: "bc_loss".into(),
                points: vec![(0.0, 1.0), (1.0, 0.5), (2.0, 0.25)],
                stage_break: Some(1.5),
            },
            Curve { title: "q_data".into(), points: vec![(0.0, f64::NAN), (1.0, 3.0)], stage_break: None },
            Curve { title: "empty".into(), points: vec![], stage_break: None },
            Curve { title: "flat".into(), points: vec![(0.0, 2.0), (1.0, 2.0)], stage_break: None },
        ];
        let png = render(&curves).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let pm = Pixmap::decode_png(&png).unwrap();
        assert_eq!((pm.width(), pm.height()), (3 * PANEL_W, 2 * PANEL_H));
    }
}
