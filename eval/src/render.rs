//! Top-view pictures of the world (PNG, via tiny-skia): the lot with slot numbers,
//! parked cars, the EV and OV with their start regions and targets, lidar beams, paths
//! and trajectories coloured by speed. People check a world by looking at it.

use anyhow::Context;
use seg_world::{Lot, Obb, Region, World};
use std::path::Path as FsPath;
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, Stroke, Transform};

/// An RGBA colour.
pub type Rgba = [u8; 4];

pub const BACKGROUND: Rgba = [236, 236, 232, 255];
pub const ASPHALT: Rgba = [200, 200, 196, 255];
pub const LINE: Rgba = [250, 250, 250, 255];
pub const WALL: Rgba = [70, 70, 76, 255];
pub const PARKED: Rgba = [150, 150, 160, 255];
pub const EV: Rgba = [214, 39, 40, 255];
pub const OV: Rgba = [31, 119, 180, 255];
pub const TEXT: Rgba = [40, 40, 40, 255];

/// Height of the caption band above the lot, pixels.
const CAPTION_PX: u32 = 40;

/// A top-view canvas in world coordinates (x east, y north; north is up in the image).
#[derive(Debug)]
pub struct TopView {
    pixmap: Pixmap,
    px_per_m: f32,
    min: [f64; 2],
    max_y: f64,
}

impl TopView {
    /// A canvas covering the lot's bounds plus a margin, with a caption band on top.
    pub fn new(lot: &Lot, px_per_m: f32) -> anyhow::Result<Self> {
        let (mut min, mut max) = lot.bounds();
        // Room for the slot numbers behind the rows.
        for k in 0..2 {
            min[k] -= 1.5;
            max[k] += 1.5;
        }
        let w = ((max[0] - min[0]) * f64::from(px_per_m)).ceil() as u32;
        let h = ((max[1] - min[1]) * f64::from(px_per_m)).ceil() as u32 + CAPTION_PX;
        let mut pixmap = Pixmap::new(w, h).context("canvas size is zero or too large")?;
        pixmap.fill(color(BACKGROUND));
        Ok(Self { pixmap, px_per_m, min, max_y: max[1] })
    }

    /// World point to pixel coordinates.
    pub fn to_px(&self, p: [f64; 2]) -> (f32, f32) {
        let s = f64::from(self.px_per_m);
        (((p[0] - self.min[0]) * s) as f32, ((self.max_y - p[1]) * s) as f32 + CAPTION_PX as f32)
    }

    fn polygon(&self, pts: &[[f64; 2]]) -> Option<tiny_skia::Path> {
        self.path(pts, true)
    }

    fn polyline(&self, pts: &[[f64; 2]]) -> Option<tiny_skia::Path> {
        self.path(pts, false)
    }

    /// The pixel path through `pts`, closed or open.
    fn path(&self, pts: &[[f64; 2]], closed: bool) -> Option<tiny_skia::Path> {
        let mut pb = PathBuilder::new();
        let (x, y) = self.to_px(*pts.first()?);
        pb.move_to(x, y);
        for p in &pts[1..] {
            let (x, y) = self.to_px(*p);
            pb.line_to(x, y);
        }
        if closed {
            pb.close();
        }
        pb.finish()
    }

    /// Fills a polygon given in world coordinates.
    pub fn fill_polygon(&mut self, pts: &[[f64; 2]], rgba: Rgba) {
        if let Some(path) = self.polygon(pts) {
            self.pixmap.fill_path(&path, &paint(rgba), FillRule::Winding, Transform::identity(), None);
        }
    }

    /// Strokes a polyline given in world coordinates (`closed` joins the ends).
    pub fn stroke(&mut self, pts: &[[f64; 2]], rgba: Rgba, width_px: f32, closed: bool) {
        let path = if closed { self.polygon(pts) } else { self.polyline(pts) };
        if let Some(path) = path {
            let stroke = Stroke { width: width_px, ..Stroke::default() };
            self.pixmap.stroke_path(&path, &paint(rgba), &stroke, Transform::identity(), None);
        }
    }

    /// A dashed polyline: every other `dash_m` of length is drawn.
    pub fn stroke_dashed(&mut self, pts: &[[f64; 2]], rgba: Rgba, width_px: f32, dash_m: f64) {
        let mut acc = 0.0;
        let mut on = true;
        let mut run: Vec<[f64; 2]> = pts.first().copied().into_iter().collect();
        for w in pts.windows(2) {
            let d = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            acc += d;
            run.push(w[1]);
            if acc >= dash_m {
                if on {
                    self.stroke(&run, rgba, width_px, false);
                }
                on = !on;
                acc = 0.0;
                run = vec![w[1]];
            }
        }
        if on && run.len() > 1 {
            self.stroke(&run, rgba, width_px, false);
        }
    }

    /// A filled circle of radius `r_px` pixels at a world point.
    pub fn dot(&mut self, p: [f64; 2], r_px: f32, rgba: Rgba) {
        let (x, y) = self.to_px(p);
        if let Some(path) = PathBuilder::from_circle(x, y, r_px) {
            self.pixmap.fill_path(&path, &paint(rgba), FillRule::Winding, Transform::identity(), None);
        }
    }

    /// An oriented box: fill, outline, and a mark on its front half.
    pub fn car(&mut self, obb: &Obb, fill: Rgba, outline: Rgba) {
        let c = obb.corners();
        self.fill_polygon(&c, fill);
        self.stroke(&c, outline, 1.5, true);
        // Windscreen mark: a line across the box at 60 % of its length toward the front.
        let a = obb.center.transform_point([0.3 * obb.half_length_m, obb.half_width_m * 0.8]);
        let b = obb.center.transform_point([0.3 * obb.half_length_m, -obb.half_width_m * 0.8]);
        self.stroke(&[a, b], outline, 2.0, false);
    }

    /// An outlined, diagonally hatched rectangle (a target slot).
    pub fn hatched(&mut self, obb: &Obb, rgba: Rgba) {
        let c = obb.corners();
        self.stroke(&c, rgba, 2.5, true);
        let (l, w) = (obb.half_length_m, obb.half_width_m);
        let mut t = -l - w;
        while t < l + w {
            // Segment of the line u - v = t clipped to the box [-l, l] x [-w, w].
            let u0 = t.max(-l).max(-w + t);
            let u1 = (w + t).min(l);
            if u1 > u0 {
                let p = obb.center.transform_point([u0, u0 - t]);
                let q = obb.center.transform_point([u1, u1 - t]);
                self.stroke(&[p, q], rgba, 1.0, false);
            }
            t += 0.6;
        }
    }

    /// A translucent start region.
    pub fn region(&mut self, r: &Region, rgba: Rgba) {
        let pts = [[r.min[0], r.min[1]], [r.max[0], r.min[1]], [r.max[0], r.max[1]], [r.min[0], r.max[1]]];
        self.fill_polygon(&pts, [rgba[0], rgba[1], rgba[2], 70]);
        self.stroke(&pts, rgba, 1.5, true);
    }

    /// The lot: asphalt, slot lines, walls, parked cars, and slot numbers behind the rows.
    pub fn lot(&mut self, world: &World) {
        let lot = world.lot();
        let c = &lot.config;
        let (a, xl) = (0.5 * c.aisle_width_m, c.row_length_m());
        let (ew, ee) = (c.aisle_extension_west_m, c.aisle_extension_east_m);
        let back = a + c.slot_depth_m;
        let rect = |x0: f64, y0: f64, x1: f64, y1: f64| [[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
        self.fill_polygon(&rect(-ew, -a, xl + ee, a), ASPHALT);
        self.fill_polygon(&rect(0.0, a, xl, back), ASPHALT);
        self.fill_polygon(&rect(0.0, -back, xl, -a), ASPHALT);
        for slot in lot.slots() {
            self.stroke(&slot.area().corners(), LINE, 1.5, true);
        }
        for o in world.obstacles() {
            match o.kind {
                seg_world::ObstacleKind::Wall => self.fill_polygon(&o.obb.corners(), WALL),
                _ => self.car(&o.obb, PARKED, [90, 90, 100, 255]),
            }
        }
        let label_offset = 0.5 * c.slot_depth_m + c.wall_thickness_m + 0.6;
        for slot in lot.slots() {
            let p = slot.center.transform_point([label_offset, 0.0]);
            let (x, y) = self.to_px(p);
            self.text_centered(x, y, &slot.index.to_string(), 2, TEXT);
        }
    }

    /// Text in the caption band.
    pub fn caption(&mut self, s: &str) {
        self.text(8.0, 10.0, s, 3, TEXT);
    }

    /// Draws `s` with the built-in 5x7 font, top-left at pixel `(x, y)`, `scale` px/dot.
    pub fn text(&mut self, x: f32, y: f32, s: &str, scale: u32, rgba: Rgba) {
        draw_text(&mut self.pixmap, x, y, s, scale, rgba);
    }

    /// Text centred on pixel `(x, y)`.
    pub fn text_centered(&mut self, x: f32, y: f32, s: &str, scale: u32, rgba: Rgba) {
        let w = (s.chars().count() as f32 * 6.0 - 1.0) * scale as f32;
        let h = 7.0 * scale as f32;
        self.text(x - 0.5 * w, y - 0.5 * h, s, scale, rgba);
    }

    /// Canvas size in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.pixmap.width(), self.pixmap.height())
    }

    /// The RGBA pixel at `(x, y)`, for tests.
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgba> {
        self.pixmap.pixel(x, y).map(|c| {
            let c = c.demultiply();
            [c.red(), c.green(), c.blue(), c.alpha()]
        })
    }

    /// Writes the picture as PNG.
    pub fn save_png(&self, path: &FsPath) -> anyhow::Result<()> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        self.pixmap.save_png(path).with_context(|| format!("writing {}", path.display()))
    }
}

/// The speed colour ramp (`seg_common::color`, the same as the viewer's).
pub use seg_common::color::speed_color;

/// Draws `s` on any pixmap with the built-in 5x7 font (digits, A-Z, a few signs; other
/// characters as a box), top-left at pixel `(x, y)`, `scale` pixels per dot, 6 dots per
/// character. Shared by the top views and the trainer's curve plots.
pub fn draw_text(pixmap: &mut Pixmap, x: f32, y: f32, s: &str, scale: u32, rgba: Rgba) {
    let sc = scale as f32;
    let mut cx = x;
    let p = paint(rgba);
    for ch in s.chars() {
        for (r, bits) in glyph(ch).iter().enumerate() {
            for col in 0..5 {
                if bits & (0x10 >> col) != 0
                    && let Some(rect) = tiny_skia::Rect::from_xywh(cx + col as f32 * sc, y + r as f32 * sc, sc, sc)
                {
                    pixmap.fill_rect(rect, &p, Transform::identity(), None);
                }
            }
        }
        cx += 6.0 * sc;
    }
}

fn color(c: Rgba) -> Color {
    Color::from_rgba8(c[0], c[1], c[2], c[3])
}

fn paint(c: Rgba) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(color(c));
    p.anti_alias = true;
    p
}

/// 5x7 bitmap glyphs (rows top to bottom, bit 4 = leftmost column).
fn glyph(ch: char) -> [u8; 7] {
    match ch.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        '#' => [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A],
        ' ' => [0; 7],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seg_world::{LotConfig, Pose2};

    #[test]
    fn world_points_land_where_expected() {
        let lot = Lot::new(LotConfig::default()).unwrap();
        let world = World::new(lot.clone(), &[]);
        let mut view = TopView::new(&lot, 10.0).unwrap();
        view.lot(&world);
        let obb = Obb::new(Pose2::new(-10.0, 0.0, 0.0), 2.35, 0.95);
        view.car(&obb, EV, EV);
        let (x, y) = view.to_px([-10.0, 0.0]);
        assert_eq!(view.pixel(x as u32, y as u32), Some(EV));
        // North is up: a point with larger y has a smaller pixel row.
        assert!(view.to_px([0.0, 5.0]).1 < view.to_px([0.0, -5.0]).1);
        // A wall pixel is wall-coloured.
        let wall = world.lot().walls()[0];
        let (wx, wy) = view.to_px([wall.center.x_m, wall.center.y_m]);
        assert_eq!(view.pixel(wx as u32, wy as u32), Some(WALL));
    }

    #[test]
    fn speed_colours_ramp_from_blue_to_red() {
        let slow = speed_color(0.0, 2.5);
        let fast = speed_color(2.5, 2.5);
        assert!(slow[2] > slow[0] && fast[0] > fast[2]);
        assert_eq!(speed_color(-2.5, 2.5), fast);
    }
}
