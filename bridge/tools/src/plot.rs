//! PNG line charts with `plotters` (bitmap backend, text through `ab_glyph`
//! with DejaVu Sans from Debian's `fonts-dejavu-core`), for `moca demo` and
//! `moca plot LOGFILE`. The functions take series and return what they drew,
//! so tests can count samples instead of looking at pictures.
//!
//! The paper's figures that both commands draw (Figs. 3-7) are laid out here
//! once ([`Figure`]): each command computes a [`FigureSeries`] from its own
//! source (the demo's runs, a log's samples) and draws it with
//! [`FigureSeries::draw`]; their series CSVs go through [`long_csv`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

use moca_config::Mode;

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

/// An output file or directory that could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct WriteError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// Write `text` to `path` and list the file in `files`.
pub fn write_file(path: &Path, text: &str, files: &mut Vec<PathBuf>) -> Result<(), WriteError> {
    std::fs::write(path, text).map_err(|source| WriteError {
        path: path.to_path_buf(),
        source,
    })?;
    files.push(path.to_path_buf());
    Ok(())
}

/// Create the directory `path` (and its parents).
pub fn create_dir(path: &Path) -> Result<(), WriteError> {
    std::fs::create_dir_all(path).map_err(|source| WriteError {
        path: path.to_path_buf(),
        source,
    })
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

/// One of the paper's figures drawn by both `moca demo` and `moca plot`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Figure {
    /// End effector in the world and robot frames, base pose, phase bands.
    Fig3,
    /// Arm joint ranges in the locomotion phase, per mode.
    Fig4,
    /// High-passed tracking error in the manipulation phase, per mode.
    Fig5,
    /// Indices during door opening, MLM vs Manipulation.
    Fig6,
    /// Indices under the interaction force, MLM vs CLM.
    Fig7,
}

/// What a [`Figure`] looks like: everything but its series.
struct Layout {
    title: &'static str,
    x_label: &'static str,
    /// (title, y label) per panel, top to bottom.
    panels: &'static [(&'static str, &'static str)],
    size: (u32, u32),
}

const INDEX_PANELS: &[(&str, &str)] = &[
    ("manipulability sigma_min / sigma_max", "-"),
    ("joint-limit index omega(q_r)", "-"),
];

impl Figure {
    /// The file stem: `fig3` .. `fig7`.
    pub const fn name(self) -> &'static str {
        match self {
            Figure::Fig3 => "fig3",
            Figure::Fig4 => "fig4",
            Figure::Fig5 => "fig5",
            Figure::Fig6 => "fig6",
            Figure::Fig7 => "fig7",
        }
    }

    /// The PNG's file name.
    pub fn png(self) -> String {
        format!("{}.png", self.name())
    }

    /// Figs. 6 and 7: the modes of the door-opening phase they compare, MLM
    /// first (the other figures compare no fixed pair: empty).
    pub const fn compared_modes(self) -> &'static [Mode] {
        match self {
            Figure::Fig6 => &[Mode::Mlm, Mode::Manipulation],
            Figure::Fig7 => &[Mode::Mlm, Mode::Clm],
            _ => &[],
        }
    }

    fn layout(self) -> Layout {
        match self {
            Figure::Fig3 => Layout {
                title: "Fig. 3: door opening (Locomotion -> Manipulation -> MLM)",
                x_label: "time (s)",
                panels: &[
                    ("end effector, world frame", "m"),
                    ("end effector, robot frame", "m"),
                    ("base pose, world frame", "m, rad"),
                ],
                size: (1200, 1100),
            },
            Figure::Fig4 => Layout {
                title: "Fig. 4: arm joint ranges in the locomotion phase",
                x_label: "joint",
                panels: &[("range max(q) - min(q)", "rad")],
                size: (900, 600),
            },
            Figure::Fig5 => Layout {
                title:
                    "Fig. 5: end-effector tracking error (high-passed) in the manipulation phase",
                x_label: "time in phase (s)",
                panels: &[("|e - moving average(e, 0.5 s)|", "m")],
                size: (900, 600),
            },
            Figure::Fig6 => Layout {
                title: "Fig. 6: indices during door opening, MLM vs Manipulation",
                x_label: "time in phase (s)",
                panels: INDEX_PANELS,
                size: (900, 800),
            },
            Figure::Fig7 => Layout {
                title: "Fig. 7: indices under the interaction force, MLM vs CLM",
                x_label: "time in phase (s)",
                panels: INDEX_PANELS,
                size: (900, 800),
            },
        }
    }

    /// How many panels the figure stacks.
    pub fn panel_count(self) -> usize {
        self.layout().panels.len()
    }
}

/// The series of one [`Figure`], the common input of `moca demo` and `moca
/// plot`: per panel (top to bottom) its lines, and the bands shaded on every
/// panel.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureSeries {
    pub figure: Figure,
    /// One entry per panel of the figure.
    pub panels: Vec<Vec<Series>>,
    pub bands: Vec<Band>,
}

impl FigureSeries {
    /// The figure with these lines per panel (top to bottom) and no bands.
    pub fn new(figure: Figure, panels: Vec<Vec<Series>>) -> Self {
        FigureSeries {
            figure,
            panels,
            bands: Vec::new(),
        }
    }

    /// The figure with no lines yet (an empty list per panel) and no bands.
    pub fn empty(figure: Figure) -> Self {
        Self::new(figure, vec![Vec::new(); figure.panel_count()])
    }

    /// Add one line to each panel, in panel order (as a mode adds its
    /// manipulability and omega to Figs. 6 and 7); extra lines are ignored.
    pub fn push(&mut self, lines: impl IntoIterator<Item = Series>) {
        for (panel, s) in self.panels.iter_mut().zip(lines) {
            panel.push(s);
        }
    }

    /// (panel, series name, points given), in the order [`PlotStats::series`]
    /// lists what was drawn.
    pub fn given(&self) -> Vec<(usize, String, usize)> {
        given(self.panels.iter().map(Vec::as_slice))
    }

    /// Draw the figure into the PNG at `path`.
    pub fn draw(&self, path: &Path) -> Result<PlotStats, PlotError> {
        let l = self.figure.layout();
        let panels: Vec<Panel> = l
            .panels
            .iter()
            .enumerate()
            .map(|(k, &(title, y_label))| Panel {
                title: title.into(),
                y_label: y_label.into(),
                series: self.panels.get(k).cloned().unwrap_or_default(),
                bands: self.bands.clone(),
            })
            .collect();
        line_chart(path, l.title, l.x_label, &panels, l.size)
    }
}

/// (panel, series name, points given) of panels' series, in the order
/// [`PlotStats::series`] lists what [`line_chart`] drew.
pub fn given<'a>(panels: impl IntoIterator<Item = &'a [Series]>) -> Vec<(usize, String, usize)> {
    panels
        .into_iter()
        .enumerate()
        .flat_map(|(k, p)| p.iter().map(move |s| (k, s.name.clone(), s.points.len())))
        .collect()
}

/// Fig. 4's line of one mode: (joint number 1..7, range).
pub fn joint_range_series(name: impl Into<String>, ranges: &[f64; 7]) -> Series {
    Series {
        name: name.into(),
        points: ranges
            .iter()
            .enumerate()
            .map(|(i, v)| ((i + 1) as f64, *v))
            .collect(),
    }
}

/// A long-format CSV of series: the header `key,x,y`, then one row
/// `name,x,y` per `every`-th point of each series; `digits` are the decimals
/// of x and y (`None`: Rust's shortest exact form).
pub fn long_csv(
    [key, x, y]: [&str; 3],
    series: &[Series],
    every: usize,
    digits: Option<(usize, usize)>,
) -> String {
    let mut s = format!("{key},{x},{y}\n");
    for se in series {
        for (a, b) in se.points.iter().step_by(every.max(1)) {
            let _ = match digits {
                Some((da, db)) => writeln!(s, "{},{a:.da$},{b:.db$}", se.name),
                None => writeln!(s, "{},{a},{b}", se.name),
            };
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(name: &str, n: usize) -> Series {
        Series {
            name: name.into(),
            points: (0..n).map(|i| (i as f64 * 0.25, 1.0 / 3.0)).collect(),
        }
    }

    #[test]
    fn long_csv_rows_step_and_digits() {
        let s = [line("a", 25), line("b", 3)];
        let t = long_csv(["mode", "t", "v"], &s, 10, Some((3, 7)));
        let rows: Vec<&str> = t.lines().collect();
        assert_eq!(rows[0], "mode,t,v");
        // a: points 0, 10, 20; b: point 0.
        assert_eq!(rows.len(), 1 + 3 + 1);
        assert_eq!(rows[2], "a,2.500,0.3333333");
        assert_eq!(rows[4], "b,0.000,0.3333333");
        let t = long_csv(["series", "t", "v"], &s, 1, None);
        assert_eq!(t.lines().count(), 1 + 25 + 3);
        assert_eq!(t.lines().nth(2), Some("a,0.25,0.3333333333333333"));
    }

    #[test]
    fn figure_series_has_a_list_per_panel_and_counts_what_it_gives() {
        let mut f = FigureSeries::empty(Figure::Fig6);
        assert_eq!(f.panels.len(), 2);
        f.push([line("mlm", 5), line("mlm", 4), line("extra", 9)]);
        f.push([line("clm", 2)]);
        assert_eq!(
            f.given(),
            [
                (0, "mlm".to_string(), 5),
                (0, "clm".to_string(), 2),
                (1, "mlm".to_string(), 4)
            ]
        );
        assert_eq!(FigureSeries::empty(Figure::Fig3).panels.len(), 3);
        assert_eq!(Figure::Fig7.png(), "fig7.png");
        assert_eq!(Figure::Fig7.compared_modes(), [Mode::Mlm, Mode::Clm]);
        assert!(Figure::Fig4.compared_modes().is_empty());
    }

    #[test]
    fn joint_ranges_are_numbered_from_one() {
        let s = joint_range_series("clm", &[0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5]);
        assert_eq!(s.points.first(), Some(&(1.0, 0.5)));
        assert_eq!(s.points.last(), Some(&(7.0, 3.5)));
    }
}
