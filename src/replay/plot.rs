//! The replay's plot: orientation (roll, pitch, yaw) and gyro bias over time, as a PNG (plotters, with the
//! bundled DejaVu Sans font of `assets/fonts`, so that no system font library is needed).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

/// A time series of bounded size: when full it keeps every other point and doubles its stride, so a replay of any
/// length plots with constant memory.
#[derive(Debug)]
pub struct Series {
    capacity: usize,
    stride: u64,
    seen: u64,
    /// `(t_s, roll, pitch, yaw (deg), bias x, y, z (deg/s))`.
    points: Vec<[f64; 7]>,
}

impl Series {
    /// A series of at most `capacity` points (at least 2).
    pub fn new(capacity: usize) -> Self {
        Self { capacity: capacity.max(2), stride: 1, seen: 0, points: Vec::with_capacity(capacity.max(2)) }
    }

    /// Adds a point; kept when it falls on the current stride.
    pub fn push(&mut self, point: [f64; 7]) {
        if self.seen.is_multiple_of(self.stride) {
            if self.points.len() == self.capacity {
                let kept: Vec<[f64; 7]> = self.points.iter().step_by(2).copied().collect();
                self.points = kept;
                self.stride *= 2;
            }
            if self.seen.is_multiple_of(self.stride) {
                self.points.push(point);
            }
        }
        self.seen += 1;
    }

    /// The points kept.
    pub fn points(&self) -> &[[f64; 7]] {
        &self.points
    }
}

fn range(points: &[[f64; 7]], columns: std::ops::Range<usize>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in points {
        for &v in &p[columns.clone()] {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if lo < hi {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    } else if lo.is_finite() {
        (lo - 1.0, hi + 1.0)
    } else {
        (-1.0, 1.0)
    }
}

/// Draws the series into a PNG at `path`.
pub fn draw(series: &Series, path: &Path) -> Result<(), String> {
    let points = series.points();
    if points.is_empty() {
        return Err("no estimate to plot".to_owned());
    }
    register_font("sans-serif", FontStyle::Normal, include_bytes!("../../assets/fonts/DejaVuSans.ttf"))
        .map_err(|_| "the bundled font could not be loaded".to_owned())?;
    let root = BitMapBackend::new(path, (1200, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (upper, lower) = root.split_vertically(400);
    let (t0, t1) = (points[0][0], points[points.len() - 1][0].max(points[0][0] + 1e-3));
    let colors = [RED, RGBColor(0, 150, 0), BLUE];
    for (area, title, unit, cols, names) in [
        (&upper, "orientation (body to ENU)", "angle (°)", 1..4, ["roll", "pitch", "yaw"]),
        (&lower, "gyro bias", "bias (°/s)", 4..7, ["x", "y", "z"]),
    ] {
        let (lo, hi) = range(points, cols.clone());
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(t0..t1, lo..hi)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(unit)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, c) in cols.enumerate() {
            let color = colors[i];
            chart
                .draw_series(LineSeries::new(points.iter().map(|p| (p[0], p[c])), color))
                .map_err(|e| e.to_string())?
                .label(names[i])
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}
