//! `rodshape shape --svg FILE`: one shape in three orthographic views, for reports.

use std::path::Path;

use anyhow::Context;
use glam::DVec3;
use plotters::prelude::*;

/// The three views: name, the two coordinates drawn (indices into x, y, z) and their names.
const VIEWS: [(&str, usize, usize, &str, &str); 3] = [
    ("top (x-y)", 0, 1, "x (m)", "y (m)"),
    ("side (x-z)", 0, 2, "x (m)", "z (m)"),
    ("front (y-z)", 1, 2, "y (m)", "z (m)"),
];

/// Writes the centreline `positions` (base frame) as an SVG of three orthographic
/// views at one common scale, the base and the tip marked.
pub fn write_shape_svg(path: &Path, positions: &[DVec3], title: &str) -> anyhow::Result<()> {
    let mut svg = String::new();
    let mut draw = || -> Result<(), Box<dyn std::error::Error>> {
        let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
        for p in positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        // One scale for every view: the largest extent, with a margin.
        let half = 0.55 * (hi - lo).max_element().max(1e-9);
        let mid = 0.5 * (lo + hi);
        let root = SVGBackend::with_string(&mut svg, (1260, 480)).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        let panels = root.split_evenly((1, 3));
        for (panel, (name, a, b, a_name, b_name)) in panels.iter().zip(VIEWS) {
            let range = |i: usize| mid[i] - half..mid[i] + half;
            let mut chart = ChartBuilder::on(panel)
                .caption(name, ("sans-serif", 16))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(50)
                .build_cartesian_2d(range(a), range(b))?;
            chart
                .configure_mesh()
                .x_desc(a_name)
                .y_desc(b_name)
                .x_labels(5)
                .y_labels(5)
                .draw()?;
            let points: Vec<(f64, f64)> = positions.iter().map(|p| (p[a], p[b])).collect();
            chart.draw_series(LineSeries::new(points.clone(), BLUE.stroke_width(3)))?;
            if let (Some(base), Some(tip)) = (points.first(), points.last()) {
                chart.draw_series([Circle::new(*base, 5, BLACK.filled())])?;
                chart.draw_series([Circle::new(*tip, 5, RED.filled())])?;
            }
        }
        root.present()?;
        Ok(())
    };
    draw()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("cannot draw {}", path.display()))?;
    rodshape::files::write_atomic(path, svg.as_bytes()).with_context(|| format!("cannot write {}", path.display()))
}
