//! PNG line charts with `plotters` (bitmap backend, text through `ab_glyph`
//! with DejaVu Sans from Debian's `fonts-dejavu-core`), for `moca demo` and a
//! later `moca plot LOGFILE`. The functions take series and return what they
//! drew, so tests can count samples instead of looking at pictures.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

/// Where the font is looked for (Debian/Ubuntu: `apt-get install fonts-dejavu-core`).
pub const FONT_PATHS: [&str; 2] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// A plotting failure.
#[derive(Debug, Clone, thiserror::Error)]
pub enum PlotError {
    /// No usable font.
    #[error("no font for the plot labels: {0} (install Debian's fonts-dejavu-core)")]
    Font(String),
    /// The drawing backend failed.
    #[error("drawing {path}: {reason}")]
    Draw { path: PathBuf, reason: String },
    /// Nothing to draw.
    #[error("{0}: no panel to draw")]
    Empty(PathBuf),
}

/// One line.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    /// (x, y) points; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
}

/// A shaded x interval (a mode band of Fig. 3).
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub start: f64,
    pub end: f64,
    pub label: String,
    /// Palette index.
    pub color: usize,
}

/// One chart of a figure (figures stack panels vertically).
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub bands: Vec<Band>,
}

/// What was drawn.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlotStats {
    /// (panel index, series name, points drawn).
    pub series: Vec<(usize, String, usize)>,
    /// Bands drawn.
    pub bands: usize,
    /// The PNG's size in pixels.
    pub size: (u32, u32),
}

static FONT: OnceLock<Result<(), String>> = OnceLock::new();

/// Register DejaVu Sans as plotters' "sans-serif" (once per process).
pub fn ensure_font() -> Result<(), PlotError> {
    FONT.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                // plotters keeps a 'static reference: the font lives as long as the process.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{p} is not a usable TrueType font"));
            }
        }
        Err(format!("none of {FONT_PATHS:?} exists"))
    })
    .clone()
    .map_err(PlotError::Font)
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
];

/// Colour `i` of the palette.
pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    let m = 0.05 * (hi - lo);
    (lo - m, hi + m)
}

/// Draw `panels` stacked into a PNG at `path` with a common x axis label.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel],
    size: (u32, u32),
) -> Result<PlotStats, PlotError> {
    if panels.is_empty() {
        return Err(PlotError::Empty(path.to_path_buf()));
    }
    ensure_font()?;
    let draw_err = |e: String| PlotError::Draw {
        path: path.to_path_buf(),
        reason: e,
    };
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(e.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| draw_err(e.to_string()))?;
    let areas = root.split_evenly((panels.len(), 1));
    let mut stats = PlotStats {
        size,
        ..PlotStats::default()
    };
    let (x_lo, x_hi) = range(
        panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)))
            .chain(
                panels
                    .iter()
                    .flat_map(|p| p.bands.iter().flat_map(|b| [b.start, b.end])),
            ),
    );
    for (k, (panel, area)) in panels.iter().zip(areas.iter()).enumerate() {
        let (y_lo, y_hi) = range(
            panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1)),
        );
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(x_lo..x_hi, y_lo..y_hi)
            .map_err(|e| draw_err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(panel.y_label.as_str())
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| draw_err(e.to_string()))?;
        for b in &panel.bands {
            let c = color(b.color).mix(0.12);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(b.start, y_lo), (b.end, y_hi)],
                    c.filled(),
                )))
                .map_err(|e| draw_err(e.to_string()))?;
            let mid = 0.5 * (b.start + b.end);
            chart
                .draw_series(std::iter::once(Text::new(
                    b.label.clone(),
                    (mid - 0.04 * (x_hi - x_lo), y_hi - 0.02 * (y_hi - y_lo)),
                    ("sans-serif", 11).into_font().color(&BLACK),
                )))
                .map_err(|e| draw_err(e.to_string()))?;
            stats.bands += 1;
        }
        for (i, s) in panel.series.iter().enumerate() {
            let c = color(i);
            let pts: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
                .collect();
            let n = pts.len();
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(|e| draw_err(e.to_string()))?
                .label(s.name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            stats.series.push((k, s.name.clone(), n));
        }
        if !panel.series.is_empty() {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| draw_err(e.to_string()))?;
        }
    }
    root.present().map_err(|e| draw_err(e.to_string()))?;
    Ok(stats)
}
