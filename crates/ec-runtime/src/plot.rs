//! PNG plots (plotters): the demonstrated force profile with segment boundaries, like the
//! paper's force-profile figure.

use std::path::{Path, PathBuf};

use anyhow::Context;
use ec_augment::Segment;
use plotters::prelude::*;

use ec_rig::demo_file::DemoFile;

const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers the plot font once: `EC_FONT`, else Debian's DejaVu Sans (fonts-dejavu-core).
fn ensure_font() -> anyhow::Result<()> {
    static FONT: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    FONT.get_or_init(|| {
        let path = std::env::var_os("EC_FONT").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(DEFAULT_FONT));
        let bytes =
            std::fs::read(&path).map_err(|e| format!("no font at {} ({e}): apt-get install fonts-dejavu-core, or set EC_FONT to a .ttf", path.display()))?;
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

/// What a trial recording shows over time: mechanism joints (truth), applied force along the
/// mechanism's axes, and the policy's step changes.
struct TrialSeries {
    label: String,
    joints: Vec<(f64, [f64; 2])>,
    forces: Vec<(f64, [f64; 3])>,
    steps: Vec<(f64, String)>,
    lock: bool,
}

fn read_trial(label: &str, path: &Path) -> anyhow::Result<TrialSeries> {
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};
    let recording = ec_rig::recording::read(path)?;
    let mut joints = Vec::new();
    let mut raw_forces = Vec::new();
    let mut steps = Vec::new();
    let mut base: Option<UnitQuaternion<f64>> = None;
    let mut lock = true;
    for m in &recording.messages {
        let t = m.time_s();
        match m.topic() {
            crate::trials::TOPIC_TRUTH => {
                let v = m.json()?;
                let jp: Vec<f64> = serde_json::from_value(v["joint_positions"].clone()).unwrap_or_default();
                let bp: Vec<f64> = serde_json::from_value(v["base_pose"].clone()).unwrap_or_default();
                lock = v["kind"].as_u64() == Some(u64::from(ec_rig::messages::mechanism_kind::LOCK));
                if bp.len() == 7 && base.is_none() {
                    base = Some(UnitQuaternion::from_quaternion(Quaternion::new(bp[3], bp[4], bp[5], bp[6])));
                }
                if jp.len() == 2 {
                    joints.push((t, [jp[0], jp[1]]));
                }
            }
            ec_rig::recorder::TOPIC_WRENCH => {
                let v = m.json()?;
                let e: Vec<f64> = serde_json::from_value(v["external"].clone()).unwrap_or_default();
                if e.len() >= 3 {
                    raw_forces.push((t, Vector3::new(-e[0], -e[1], -e[2])));
                }
            }
            crate::trials::TOPIC_STEP => {
                let v = m.json()?;
                let name = match v["step"].as_u64() {
                    Some(i) => format!("step {}", i + 1),
                    None => "hold".into(),
                };
                steps.push((t, name));
            }
            _ => {}
        }
    }
    anyhow::ensure!(!joints.is_empty(), "{}: no {} messages: not a trial recording of `ec trials`", path.display(), crate::trials::TOPIC_TRUTH);
    let r = base.unwrap_or_else(UnitQuaternion::identity);
    // Lock: along the slide (its x axis) and vertical; drawer: along the pull (−x) and vertical.
    let (a, b) = if lock { (r * Vector3::x(), Vector3::z()) } else { (-(r * Vector3::x()), Vector3::z()) };
    let forces = raw_forces.iter().map(|(t, f)| (*t, [f.dot(&a), f.dot(&b), f.norm()])).collect();
    Ok(TrialSeries { label: label.into(), joints, forces, steps, lock })
}

/// A figure of trials side by side (one row each): mechanism joints and applied force over time,
/// with the policy's step changes — like the paper's narrow-passage figure.
pub fn trial_figure(trials: &[(String, PathBuf)], out: &Path) -> anyhow::Result<()> {
    ensure_font()?;
    let series: Vec<TrialSeries> = trials.iter().map(|(l, p)| read_trial(l, p)).collect::<anyhow::Result<_>>()?;
    if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let root = BitMapBackend::new(out, (1100, 300 * series.len() as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let rows = root.split_evenly((series.len(), 2));
    for (k, s) in series.iter().enumerate() {
        let t0 = s.joints.first().map(|j| j.0).unwrap_or(0.0);
        let t1 = s.joints.last().map(|j| j.0 - t0).unwrap_or(1.0).max(0.1);
        let (left, right) = (&rows[2 * k], &rows[2 * k + 1]);
        let (unit, scale, names) = if s.lock { ("mm", 1000.0, ["lift", "slide"]) } else { ("rad / cm", 1.0, ["handle (rad)", "drawer (cm)"]) };
        let values: Vec<(f64, [f64; 2])> =
            s.joints.iter().map(|(t, j)| (t - t0, if s.lock { [j[0] * scale, j[1] * scale] } else { [j[0], j[1] * 100.0] })).collect();
        let hi = values.iter().flat_map(|v| v.1).fold(1.0f64, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(left)
            .caption(format!("{}: mechanism", s.label), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..t1, 0.0..hi)?;
        chart.configure_mesh().x_desc("time (s)").y_desc(unit).light_line_style(WHITE.mix(0.0)).draw()?;
        for (i, color) in [BLUE, RED].into_iter().enumerate() {
            chart
                .draw_series(LineSeries::new(values.iter().map(|v| (v.0, v.1[i])), color.stroke_width(2)))?
                .label(names[i])
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        }
        for (t, name) in &s.steps {
            let t = t - t0;
            chart.draw_series(LineSeries::new(vec![(t, 0.0), (t, hi)], BLACK.mix(0.3)))?;
            chart.draw_series(std::iter::once(Text::new(name.clone(), (t + 0.01 * t1, hi * 0.95), ("sans-serif", 12))))?;
        }
        chart.configure_series_labels().border_style(BLACK.mix(0.3)).background_style(WHITE.mix(0.9)).position(SeriesLabelPosition::MiddleRight).draw()?;
        let forces: Vec<(f64, [f64; 3])> = s.forces.iter().map(|(t, f)| (t - t0, *f)).collect();
        let (lo, fhi) = forces.iter().flat_map(|f| f.1).fold((0.0f64, 1.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, fhi) = (lo.max(-40.0) - 1.0, fhi.min(40.0) + 1.0);
        let mut chart = ChartBuilder::on(right)
            .caption(format!("{}: applied force", s.label), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..t1, lo..fhi)?;
        chart.configure_mesh().x_desc("time (s)").y_desc("N").light_line_style(WHITE.mix(0.0)).draw()?;
        let fnames = if s.lock { ["along the slide", "vertical", "|F|"] } else { ["along the pull", "vertical", "|F|"] };
        for (i, color) in [RED, BLUE, BLACK].into_iter().enumerate() {
            chart
                .draw_series(LineSeries::new(forces.iter().map(|f| (f.0, f.1[i].clamp(lo, fhi))), color.stroke_width(1)))?
                .label(fnames[i])
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        }
        for (t, _) in &s.steps {
            let t = t - t0;
            chart.draw_series(LineSeries::new(vec![(t, lo), (t, fhi)], BLACK.mix(0.3)))?;
        }
        chart.configure_series_labels().border_style(BLACK.mix(0.3)).background_style(WHITE.mix(0.9)).draw()?;
    }
    root.present().with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
