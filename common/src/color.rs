//! The speed colour ramp of every picture of the stack: `seg-sim render`'s PNGs and the
//! rerun viewer's trails use this one function, so a speed has one colour everywhere.

/// Blue (standing) -> cyan -> green -> yellow -> red (full speed, either direction),
/// piecewise linear over `|speed| / max`, as RGBA.
pub fn speed_color(speed_mps: f64, max_mps: f64) -> [u8; 4] {
    let t = (speed_mps.abs() / max_mps.max(1e-9)).clamp(0.0, 1.0);
    let stops: [(f64, [f64; 3]); 5] = [
        (0.0, [48.0, 18.0, 160.0]),
        (0.25, [30.0, 160.0, 220.0]),
        (0.5, [40.0, 200.0, 90.0]),
        (0.75, [240.0, 200.0, 30.0]),
        (1.0, [220.0, 30.0, 30.0]),
    ];
    let mut out = stops[4].1;
    for w in stops.windows(2) {
        if t <= w[1].0 {
            let f = (t - w[0].0) / (w[1].0 - w[0].0);
            for (k, o) in out.iter_mut().enumerate() {
                *o = w[0].1[k] + f * (w[1].1[k] - w[0].1[k]);
            }
            break;
        }
    }
    [out[0] as u8, out[1] as u8, out[2] as u8, 255]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_hits_its_stops_and_ignores_the_direction() {
        assert_eq!(speed_color(0.0, 2.0), [48, 18, 160, 255]);
        assert_eq!(speed_color(1.0, 2.0), [40, 200, 90, 255]);
        assert_eq!(speed_color(2.0, 2.0), [220, 30, 30, 255]);
        assert_eq!(speed_color(-2.0, 2.0), speed_color(2.0, 2.0));
        assert_eq!(speed_color(9.0, 2.0), speed_color(2.0, 2.0));
        // Half-way between the first two stops.
        assert_eq!(speed_color(0.25, 2.0), [39, 89, 190, 255]);
    }
}
