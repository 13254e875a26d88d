//! Loss and metric curves of a run as a PNG (plotters, bitmap backend).
//!
//! Text needs a TrueType font: the first of `MONOBA_FONT` and the usual DejaVu / Liberation
//! paths that exists is used; without one the curves are drawn with no text (and the log says
//! so), rather than failing the run.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::log::Record;
use crate::{Result, TrainError};

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Registers a system font once; whether text can be drawn.
fn font_available() -> bool {
    static FONT: OnceLock<bool> = OnceLock::new();
    *FONT.get_or_init(|| {
        let env = std::env::var("MONOBA_FONT").ok();
        let candidates = env
            .iter()
            .map(String::as_str)
            .chain(FONT_PATHS.iter().copied());
        for p in candidates {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// Centred moving average over `window` points (shrinking at the ends).
fn smooth(values: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let half = window / 2;
    (0..values.len())
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(values.len());
            let mean = values[lo..hi].iter().map(|v| v.1).sum::<f64>() / (hi - lo) as f64;
            (values[i].0, mean)
        })
        .collect()
}

fn range(points: &[(f64, f64)]) -> (f64, f64) {
    let lo = points.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = points.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

type Series<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

fn panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    series: &[Series],
    max_step: f64,
    text: bool,
) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let all: Vec<(f64, f64)> = series.iter().flat_map(|s| s.2.iter().copied()).collect();
    let (lo, hi) = range(&all);
    let mut builder = ChartBuilder::on(area);
    builder.margin(12);
    if text {
        builder
            .caption(title, ("sans-serif", 20))
            .x_label_area_size(30)
            .y_label_area_size(55);
    }
    let mut chart = builder.build_cartesian_2d(0f64..max_step.max(1.0), lo..hi)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("step");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    for (name, color, points) in series {
        if points.is_empty() {
            continue;
        }
        let style = ShapeStyle::from(color).stroke_width(2);
        let drawn = chart.draw_series(LineSeries::new(points.iter().copied(), style))?;
        if text {
            drawn
                .label(*name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        if points.len() < 30 {
            chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, color.filled())))?;
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// Draws the curves of `records` to `path` (PNG, 1200x450): the training objective (raw and
/// smoothed) with the validation loss, and the Eigen abs_rel and RMSE-log of validation.
/// Returns whether text could be drawn.
pub fn plot(records: &[Record], path: &Path) -> Result<bool> {
    let text = font_available();
    let mut loss = Vec::new();
    let mut val_loss = Vec::new();
    let mut abs_rel = Vec::new();
    let mut rmse_log = Vec::new();
    for r in records {
        match r {
            Record::Step(s) => loss.push((s.step as f64, s.terms.total)),
            Record::Validation(v) => {
                if let Some(l) = v.val_loss {
                    val_loss.push((v.step as f64, l));
                }
                if let Some(m) = &v.metrics {
                    abs_rel.push((v.step as f64, m.abs_rel));
                    rmse_log.push((v.step as f64, m.rmse_log));
                }
            }
        }
    }
    let max_step = records.iter().map(|r| r.step()).max().unwrap_or(1) as f64;
    let window = (loss.len() / 20).max(1);
    let (w, h) = (1200u32, 450u32);
    let mut buffer = vec![255u8; (w * h * 3) as usize];
    let draw = |buffer: &mut [u8]| -> std::result::Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::with_buffer(buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(w / 2);
        panel(
            &left,
            "objective",
            &[
                ("train (raw)", RGBColor(190, 190, 230), loss.clone()),
                ("train (smoothed)", BLUE, smooth(&loss, window)),
                ("validation", RED, val_loss.clone()),
            ],
            max_step,
            text,
        )?;
        panel(
            &right,
            "Eigen metrics on the evaluation split",
            &[
                ("abs_rel", RGBColor(0, 130, 0), abs_rel.clone()),
                ("rmse_log", RGBColor(200, 100, 0), rmse_log.clone()),
            ],
            max_step,
            text,
        )?;
        root.present()?;
        Ok(())
    };
    draw(&mut buffer).map_err(|e| TrainError::bad_input(path, format!("plotting: {e}")))?;
    let img = image::RgbImage::from_raw(w, h, buffer).expect("buffer of the right size");
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| TrainError::bad_input(path, format!("encoding PNG: {e}")))?;
    crate::checkpoint::write_atomic(path, &png)?;
    Ok(text)
}
