//! PNG plots (plotters): the demonstrated force profile with segment boundaries, like the
//! paper's force-profile figure.

use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_augment::Segment;
use plotters::prelude::*;

use crate::demo_file::DemoFile;

const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers the plot font once: `EC_FONT`, else Debian's DejaVu Sans (fonts-dejavu-core).
fn ensure_font() -> anyhow::Result<()> {
    static FONT: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    FONT.get_or_init(|| {
        let path = std::env::var_os("EC_FONT").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(DEFAULT_FONT));
        let bytes = std::fs::read(&path)
            .map_err(|e| format!("no font at {} ({e}): apt-get install fonts-dejavu-core, or set EC_FONT to a .ttf", path.display()))?;
        plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice()))
            .map_err(|_| format!("{} is not a usable TrueType font", path.display()))
    })
    .clone()
    .map_err(anyhow::Error::msg)
}

/// Applied force (x, y, z, |F|) over the opening, segment boundaries as vertical lines.
pub fn force_profile(demo: &DemoFile, segments: &[Segment], out: &Path, title: &str) -> anyhow::Result<()> {
    ensure_font()?;
    let opening = demo.opening();
    let t0 = opening.samples.first().map(|s| s.time).unwrap_or(0.0);
    let series: Vec<(f64, [f64; 4])> = opening
        .samples
        .iter()
        .step_by(5)
        .map(|s| {
            let f = -s.wrench.fixed_rows::<3>(0);
            (s.time - t0, [f.x, f.y, f.z, f.norm()])
        })
        .collect();
    let t1 = series.last().map(|s| s.0).unwrap_or(1.0).max(0.1);
    let (lo, hi) = series.iter().flat_map(|s| s.1).fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let pad = 0.1 * (hi - lo).max(0.5);
    if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let root = BitMapBackend::new(out, (900, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t1, (lo - pad)..(hi + pad))?;
    chart.configure_mesh().x_desc("time since grasp (s)").y_desc("applied force (N)").light_line_style(WHITE.mix(0.0)).draw()?;
    let colors = [RED, RGBColor(0, 150, 60), BLUE, BLACK];
    let names = ["Fx", "Fy", "Fz", "|F|"];
    for k in 0..4 {
        let color = colors[k];
        chart
            .draw_series(LineSeries::new(series.iter().map(|s| (s.0, s.1[k])), color.stroke_width(if k == 3 { 2 } else { 1 })))?
            .label(names[k])
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    for (i, seg) in segments.iter().enumerate() {
        let t = seg.start_time - t0;
        chart.draw_series(LineSeries::new(vec![(t, lo - pad), (t, hi + pad)], BLACK.mix(0.35).stroke_width(1)))?;
        chart.draw_series(std::iter::once(Text::new(format!("segment {}", i + 1), (t + 0.02 * t1, hi + 0.5 * pad), ("sans-serif", 13))))?;
    }
    chart.configure_series_labels().border_style(BLACK.mix(0.3)).background_style(WHITE.mix(0.9)).draw()?;
    root.present().with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
