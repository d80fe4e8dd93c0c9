//! Line figures for `perch report` and `perch plot`: named lines, each with an optional
//! shaded band (e.g. one standard error around a mean across seeds), drawn with
//! `plotters` as SVG or PNG.
//!
//! Invariants:
//! - A [`Figure`] is plain data; [`Figure::write`] draws it in the format its file
//!   extension names (`.svg` or `.png`), and the file is replaced atomically, so a reader
//!   never sees half a figure.
//! - Non-finite points (a NaN loss, an empty bin) are skipped, never drawn at an
//!   arbitrary place; the axes span every finite point, band and reference line, unless
//!   the figure fixes a range ([`Figure::x_range`], [`Figure::y_range`]). Lines and bands
//!   are clipped to the axes either way: nothing is drawn outside the plotting area.
//! - The plotting area is [`SIZE`]; the legend goes in a column to its right (the
//!   canvas widens, and grows taller when the legend needs it, up to 50 rows: more
//!   series are summed up in one row), so it never covers a curve. The reference line is drawn after (above) every measured line.
//! - Series keep their palette index: [`PALETTE`] has 20 distinct colours; indices past
//!   it repeat the colours dashed, then dotted ([`line_style`]).
//! - Tick labels group thousands (`1,500,000`), like the report's tables.
//! - Text needs a TrueType/OpenType font (plotters lays out labels with it in both
//!   formats). The font is read once per process: `$PERCH_FONT` if set (`none`: no
//!   font), else the first of [`FONT_PATHS`] that exists, else any `.ttf` under
//!   `/usr/share/fonts` (`scripts/setup.sh` installs Debian's `fonts-dejavu-core`).
//! - A missing font never fails a figure: without one, figures are drawn without text
//!   (lines, bands and axes only, no legend) and [`font`] says so, so callers can warn.
//!   A font that `$PERCH_FONT` names but that cannot be read or parsed is an error: it
//!   was asked for.

use crate::error::Error;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where fonts are looked for, in order, when `$PERCH_FONT` is not set.
pub const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "/Library/Fonts/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Size in pixels (SVG user units and PNG pixels alike) of the chart: title, axes and
/// plotting area. The legend is added to its right.
pub const SIZE: (u32, u32) = (960, 600);

/// One named line of a figure.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// The line's points `(x, y)`, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// A shaded band `(x, low, high)` behind the line (empty: none).
    pub band: Vec<(f64, f64, f64)>,
    /// Draw the line dashed (e.g. an expectation beside a measurement).
    pub dashed: bool,
    /// Index into the palette; series that share it share a colour and line style.
    pub color: usize,
}

/// A figure: title, axis names, lines and optional horizontal reference line.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Figure {
    /// Caption above the plot.
    pub title: String,
    /// Name of the x axis.
    pub x_label: String,
    /// Name of the y axis.
    pub y_label: String,
    /// The lines, drawn in order (bands first, then every line on top).
    pub series: Vec<Series>,
    /// A dashed grey horizontal line at `y` with its legend text (e.g. the solve
    /// threshold), drawn above the lines.
    pub reference: Option<(f64, String)>,
    /// The x axis' range `(low, high)`, `low < high`; `None` (or an empty or non-finite
    /// range): what the data span.
    pub x_range: Option<(f64, f64)>,
    /// The y axis' range, as [`Figure::x_range`].
    pub y_range: Option<(f64, f64)>,
}

/// The palette: Tableau 10 (distinct on screen and in grey-scale print), then ten
/// colours picked to stay apart from those and from each other (no two of the twenty
/// closer than 60 in RGB).
pub const PALETTE: [RGBColor; 20] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 0),
    RGBColor(0, 0, 128),
    RGBColor(120, 0, 255),
    RGBColor(128, 0, 0),
    RGBColor(100, 160, 255),
    RGBColor(0, 90, 0),
    RGBColor(128, 128, 0),
    RGBColor(0, 220, 0),
    RGBColor(60, 60, 60),
    RGBColor(240, 50, 230),
];

/// How a line is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dash {
    /// A solid line.
    Solid,
    /// Dashes.
    Dashed,
    /// Dots.
    Dotted,
}

/// The colour and stroke of a series: palette colour `color % 20`; solid for the first
/// 20 indices, dashed for the next 20, dotted for the 20 after, and so on round;
/// `dashed` (a series asked to stand out as an expectation) moves it one style on.
pub fn line_style(color: usize, dashed: bool) -> (RGBColor, Dash) {
    let styles = [Dash::Solid, Dash::Dashed, Dash::Dotted];
    let round = (color / PALETTE.len()) % styles.len();
    let style = styles[(round + usize::from(dashed)) % styles.len()];
    (PALETTE[color % PALETTE.len()], style)
}

/// The reference line's colour.
const REFERENCE: RGBColor = RGBColor(90, 90, 90);

/// Legend layout: row height, the line sample's length, the gap after it and the
/// padding inside the legend's frame, in pixels; the longest label shown (characters).
const LEGEND_ROW: u32 = 20;
const LEGEND_SAMPLE: u32 = 28;
const LEGEND_GAP: u32 = 8;
const LEGEND_PAD: u32 = 10;
const LEGEND_CHARS: usize = 72;
/// The most rows a legend has (see [`Figure::legend`]), so that a figure of hundreds of
/// runs stays a reasonable size.
const LEGEND_ROWS: usize = 50;
/// Where the legend's frame starts below the canvas top (about where the plotting area
/// begins, under the title).
const LEGEND_TOP: u32 = 48;

impl Figure {
    /// Draws the figure into `path`, as SVG or PNG by its extension (in either case).
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        let fail = |why: String| Error::Plot {
            path: path.to_path_buf(),
            why,
        };
        let text = font().map_err(fail)?.is_some();
        let size = self.size(text);
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("svg") => {
                let mut svg = String::new();
                draw(
                    self,
                    SVGBackend::with_string(&mut svg, size).into_drawing_area(),
                    text,
                )
                .map_err(fail)?;
                crate::atomic::write(path, svg.as_bytes()).map_err(|e| fail(e.to_string()))
            }
            Some("png") => {
                // plotters encodes PNG only into a file: draw beside the target, then rename.
                let mut tmp = path.as_os_str().to_owned();
                tmp.push(format!(".tmp{}.png", std::process::id()));
                let tmp = PathBuf::from(tmp);
                let drawn = draw(
                    self,
                    BitMapBackend::new(&tmp, size).into_drawing_area(),
                    text,
                )
                .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| e.to_string()));
                if drawn.is_err() {
                    let _ = std::fs::remove_file(&tmp);
                }
                drawn.map_err(fail)
            }
            _ => Err(fail("the file name must end in .svg or .png".into())),
        }
    }

    /// Writes `{stem}.svg` and `{stem}.png`; returns both paths.
    pub fn write_svg_and_png(&self, stem: &Path) -> Result<[PathBuf; 2], Error> {
        let paths = ["svg", "png"].map(|ext| stem.with_extension(ext));
        for p in &paths {
            self.write(p)?;
        }
        Ok(paths)
    }

    /// The legend's entries: every series, then the reference line.
    /// At most [`LEGEND_ROWS`]: past that, the last series' rows become one
    /// `… and n more runs` row, without a line sample.
    fn legend(&self) -> Vec<(String, Option<(RGBColor, Dash)>)> {
        let reference = self
            .reference
            .as_ref()
            .map(|(_, label)| (shorten(label), Some((REFERENCE, Dash::Dashed))));
        let room = LEGEND_ROWS - usize::from(reference.is_some());
        let shown = if self.series.len() > room {
            room - 1
        } else {
            self.series.len()
        };
        let mut entries: Vec<(String, Option<(RGBColor, Dash)>)> = self.series[..shown]
            .iter()
            .map(|s| (shorten(&s.label), Some(line_style(s.color, s.dashed))))
            .collect();
        if shown < self.series.len() {
            let rest = self.series.len() - shown;
            entries.push((format!("… and {rest} more runs"), None));
        }
        entries.extend(reference);
        entries
    }

    /// The legend's size in pixels, `(0, 0)` without text or entries.
    fn legend_size(&self, text: bool) -> (u32, u32) {
        let entries = self.legend();
        if !text || entries.is_empty() {
            return (0, 0);
        }
        let font = ("sans-serif", 14).into_font();
        let widest = entries
            .iter()
            .map(|(label, _)| {
                font.box_size(label)
                    .map_or(8 * label.chars().count() as u32, |(w, _)| w)
            })
            .max()
            .unwrap_or(0);
        let rows = u32::try_from(entries.len()).unwrap_or(u32::MAX);
        (
            2 * LEGEND_PAD + LEGEND_SAMPLE + LEGEND_GAP + widest,
            (2 * LEGEND_PAD).saturating_add(rows.saturating_mul(LEGEND_ROW)),
        )
    }

    /// The canvas: [`SIZE`] plus the legend's column (with a margin each side), taller
    /// when the legend needs it.
    pub fn size(&self, text: bool) -> (u32, u32) {
        let (w, h) = self.legend_size(text);
        if w == 0 {
            return SIZE;
        }
        (
            SIZE.0 + w + 2 * LEGEND_PAD,
            SIZE.1
                .max(LEGEND_TOP.saturating_add(h).saturating_add(LEGEND_PAD)),
        )
    }

    /// The axes' ranges: those the figure fixes, else every finite point, band edge and
    /// the reference line, padded.
    fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let mut xs = Bounds::default();
        let mut ys = Bounds::default();
        for s in &self.series {
            for &(x, y) in &s.points {
                if x.is_finite() && y.is_finite() {
                    xs.add(x);
                    ys.add(y);
                }
            }
            for &(x, lo, hi) in &s.band {
                if x.is_finite() && lo.is_finite() && hi.is_finite() {
                    xs.add(x);
                    ys.add(lo);
                    ys.add(hi);
                }
            }
        }
        if let Some((y, _)) = self.reference
            && y.is_finite()
        {
            ys.add(y);
        }
        let fixed = |r: Option<(f64, f64)>| {
            r.filter(|(lo, hi)| lo.is_finite() && hi.is_finite() && lo < hi)
        };
        (
            fixed(self.x_range).unwrap_or_else(|| xs.padded(0.0)),
            fixed(self.y_range).unwrap_or_else(|| ys.padded(0.05)),
        )
    }
}

/// A label cut to [`LEGEND_CHARS`] characters (`…` marks the cut).
fn shorten(label: &str) -> String {
    if label.chars().count() <= LEGEND_CHARS {
        return label.to_string();
    }
    let mut s: String = label.chars().take(LEGEND_CHARS - 1).collect();
    s.push('…');
    s
}

/// Running minimum and maximum.
#[derive(Default)]
struct Bounds(Option<(f64, f64)>);

impl Bounds {
    fn add(&mut self, v: f64) {
        self.0 = Some(match self.0 {
            None => (v, v),
            Some((lo, hi)) => (lo.min(v), hi.max(v)),
        });
    }

    /// The range widened by `pad` of its width on each side (never empty).
    fn padded(&self, pad: f64) -> (f64, f64) {
        match self.0 {
            None => (0.0, 1.0),
            Some((lo, hi)) if hi - lo < 1e-12 => (lo - 0.5, hi + 0.5),
            Some((lo, hi)) => (lo - pad * (hi - lo), hi + pad * (hi - lo)),
        }
    }
}

/// A tick label: integers without a fraction, others with up to three digits, the
/// integer part's thousands grouped (`1,234.5`).
fn tick(v: &f64) -> String {
    let fixed = format!("{v:.3}");
    let trimmed = fixed.trim_end_matches('0').trim_end_matches('.');
    let (sign, digits) = match trimmed.strip_prefix('-') {
        Some(rest) => ("-", rest),
        None => ("", trimmed),
    };
    let (int, frac) = match digits.split_once('.') {
        Some((i, f)) => (i, Some(f)),
        None => (digits, None),
    };
    if int == "0" && frac.is_none() {
        return "0".into(); // also -0.0001 (shown as 0, never as -0)
    }
    let mut out = String::from(sign);
    for (i, c) in int.chars().enumerate() {
        if i > 0 && (int.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    if let Some(f) = frac {
        out.push('.');
        out.push_str(f);
    }
    out
}

/// The plotting area in data coordinates: `(x0, x1, y0, y1)`.
type Rect = (f64, f64, f64, f64);

/// The pieces of the polyline `points` inside `rect` (Liang–Barsky on each segment);
/// a piece ends where the line leaves the area. Non-finite points end a piece too.
fn clip_polyline(points: &[(f64, f64)], rect: Rect) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    let finite: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    if let [only] = finite.as_slice()
        && inside(*only, rect)
    {
        return vec![vec![*only]];
    }
    for w in finite.windows(2) {
        match clip_segment(w[0], w[1], rect) {
            Some((a, b)) => {
                if current.last() != Some(&a) {
                    if current.len() > 1 {
                        pieces.push(std::mem::take(&mut current));
                    }
                    current.clear();
                    current.push(a);
                }
                current.push(b);
            }
            None => {
                if current.len() > 1 {
                    pieces.push(std::mem::take(&mut current));
                }
                current.clear();
            }
        }
    }
    if current.len() > 1 {
        pieces.push(current);
    }
    pieces
}

fn inside((x, y): (f64, f64), (x0, x1, y0, y1): Rect) -> bool {
    (x0..=x1).contains(&x) && (y0..=y1).contains(&y)
}

/// The part of the segment `a`–`b` inside `rect`, if any.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    (x0, x1, y0, y1): Rect,
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x0),
        (dx, x1 - a.0),
        (-dy, a.1 - y0),
        (dy, y1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            b
        } else {
            (a.0 + t * dx, a.1 + t * dy)
        }
    };
    Some((at(t0), at(t1)))
}

/// The polygon `points` clipped to `rect` (Sutherland–Hodgman; the area is convex).
fn clip_polygon(points: &[(f64, f64)], (x0, x1, y0, y1): Rect) -> Vec<(f64, f64)> {
    type Edge = (
        fn((f64, f64), f64) -> bool,
        fn((f64, f64), (f64, f64), f64) -> (f64, f64),
        f64,
    );
    fn cross_x(a: (f64, f64), b: (f64, f64), x: f64) -> (f64, f64) {
        (x, a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0))
    }
    fn cross_y(a: (f64, f64), b: (f64, f64), y: f64) -> (f64, f64) {
        (a.0 + (b.0 - a.0) * (y - a.1) / (b.1 - a.1), y)
    }
    let edges: [Edge; 4] = [
        (|p, v| p.0 >= v, cross_x, x0),
        (|p, v| p.0 <= v, cross_x, x1),
        (|p, v| p.1 >= v, cross_y, y0),
        (|p, v| p.1 <= v, cross_y, y1),
    ];
    let mut poly: Vec<(f64, f64)> = points.to_vec();
    for (keep, cross, v) in edges {
        let mut out = Vec::with_capacity(poly.len() + 4);
        for (i, &cur) in poly.iter().enumerate() {
            let prev = poly[(i + poly.len() - 1) % poly.len()];
            match (keep(prev, v), keep(cur, v)) {
                (true, true) => out.push(cur),
                (true, false) => out.push(cross(prev, cur, v)),
                (false, true) => {
                    out.push(cross(prev, cur, v));
                    out.push(cur);
                }
                (false, false) => {}
            }
        }
        poly = out;
        if poly.is_empty() {
            break;
        }
    }
    poly
}

/// Draws `fig` on `root` (of [`Figure::size`]); `text: false` leaves out every caption,
/// label and the legend (plotters cannot lay out text without a font).
fn draw<DB: DrawingBackend>(
    fig: &Figure,
    root: DrawingArea<DB, Shift>,
    text: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (chart_column, legend_column) = root.split_horizontally(SIZE.0);
    let (chart_area, _) = chart_column.split_vertically(SIZE.1);
    let ((x0, x1), (y0, y1)) = fig.ranges();
    let rect = (x0, x1, y0, y1);
    let mut builder = ChartBuilder::on(&chart_area);
    builder.margin(14);
    if text {
        builder
            .caption(&fig.title, ("sans-serif", 22))
            .x_label_area_size(46)
            .y_label_area_size(72);
    } else {
        builder.x_label_area_size(4).y_label_area_size(4);
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
    draw_mesh(&mut chart, fig, text).map_err(e)?;
    for s in &fig.series {
        let band = band_polygon(s, rect);
        if band.len() >= 3 {
            let (color, _) = line_style(s.color, s.dashed);
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band,
                    color.mix(0.18).filled(),
                )))
                .map_err(e)?;
        }
    }
    for s in &fig.series {
        let (color, dash) = line_style(s.color, s.dashed);
        for piece in clip_polyline(&s.points, rect) {
            stroke(&mut chart, piece, color.stroke_width(2), dash).map_err(e)?;
        }
    }
    if let Some((y, _)) = &fig.reference {
        for piece in clip_polyline(&[(x0, *y), (x1, *y)], rect) {
            stroke(&mut chart, piece, REFERENCE.stroke_width(2), Dash::Dashed).map_err(e)?;
        }
    }
    if text {
        draw_legend(fig, &legend_column).map_err(e)?;
    }
    root.present().map_err(e)
}

type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The grid, and with `text` the axis labels and tick numbers.
fn draw_mesh<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    fig: &Figure,
    text: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let mut mesh = chart.configure_mesh();
    mesh.light_line_style(RGBColor(235, 235, 235));
    if text {
        mesh.x_desc(&fig.x_label)
            .y_desc(&fig.y_label)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 14));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()
}

/// A series' band as one polygon (lower edge forward, upper edge back) clipped to the
/// plot rectangle; empty when fewer than three finite points remain.
fn band_polygon(s: &Series, rect: (f64, f64, f64, f64)) -> Vec<(f64, f64)> {
    let finite = |(x, lo, hi): &&(f64, f64, f64)| x.is_finite() && lo.is_finite() && hi.is_finite();
    let band: Vec<(f64, f64)> = s
        .band
        .iter()
        .filter(finite)
        .map(|&(x, lo, _)| (x, lo))
        .chain(
            s.band
                .iter()
                .rev()
                .filter(finite)
                .map(|&(x, _, hi)| (x, hi)),
        )
        .collect();
    if band.len() >= 3 {
        clip_polygon(&band, rect)
    } else {
        Vec::new()
    }
}

/// Draws one line in `dash`'s stroke.
fn stroke<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    points: Vec<(f64, f64)>,
    style: ShapeStyle,
    dash: Dash,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    match dash {
        Dash::Solid => chart.draw_series(LineSeries::new(points, style)).map(drop),
        Dash::Dashed => chart
            .draw_series(DashedLineSeries::new(points, 9, 5, style))
            .map(drop),
        Dash::Dotted => chart
            .draw_series(DashedLineSeries::new(points, 2, 4, style))
            .map(drop),
    }
}

/// The legend, framed, at the top of `area` (the column right of the chart).
fn draw_legend<DB: DrawingBackend>(
    fig: &Figure,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let entries = fig.legend();
    let (w, h) = fig.legend_size(true);
    if entries.is_empty() {
        return Ok(());
    }
    let to_i = |v: u32| i32::try_from(v).unwrap_or(i32::MAX);
    let (left, top) = (to_i(LEGEND_PAD), to_i(LEGEND_TOP));
    area.draw(&Rectangle::new(
        [(left, top), (left + to_i(w), top + to_i(h))],
        RGBColor(160, 160, 160).stroke_width(1),
    ))?;
    let font =
        TextStyle::from(("sans-serif", 14).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    for (row, (label, sample_style)) in entries.iter().enumerate() {
        let y = top + to_i(LEGEND_PAD) + to_i(LEGEND_ROW) * to_i(row as u32) + to_i(LEGEND_ROW) / 2;
        let x = left + to_i(LEGEND_PAD);
        let sample = [(x, y), (x + to_i(LEGEND_SAMPLE), y)];
        match sample_style {
            Some((color, Dash::Solid)) => {
                area.draw(&PathElement::new(sample, color.stroke_width(2)))?
            }
            Some((color, Dash::Dashed)) => {
                area.draw(&DashedPathElement::new(sample, 9, 5, color.stroke_width(2)))?
            }
            Some((color, Dash::Dotted)) => {
                area.draw(&DashedPathElement::new(sample, 2, 4, color.stroke_width(2)))?
            }
            None => {}
        }
        let at = (x + to_i(LEGEND_SAMPLE + LEGEND_GAP), y);
        area.draw(&Text::new(label.clone(), at, font.clone()))?;
    }
    Ok(())
}

/// The font the figures' text uses, registered once per process (see the module doc for
/// where it comes from); `Ok(None)`: there is none, figures have no text.
pub fn font() -> Result<Option<&'static Path>, String> {
    static FONT: OnceLock<Result<Option<PathBuf>, String>> = OnceLock::new();
    let found = FONT.get_or_init(|| {
        let chosen = std::env::var_os("PERCH_FONT");
        let Some(path) = find_font(chosen.as_deref(), FONT_PATHS, Path::new("/usr/share/fonts"))
        else {
            return Ok(None);
        };
        let bytes = std::fs::read(&path).map_err(|e| format!("font {}: {e}", path.display()))?;
        // plotters keeps fonts for the life of the process.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{} is not a TrueType/OpenType font", path.display()))?;
        Ok(Some(path))
    });
    match found {
        Ok(p) => Ok(p.as_deref()),
        Err(e) => Err(e.clone()),
    }
}

/// What a figure's reader should know when [`font`] found none.
pub const NO_FONT: &str = "no TrueType font was found, so the figures have no text \
     (titles, axes, legends); install one (Debian: apt-get install fonts-dejavu-core, \
     which scripts/setup.sh does) or set PERCH_FONT to a .ttf file";

/// The font file to use: `chosen` (`$PERCH_FONT`; `none` for no font), else the first of
/// `known` that exists, else the first `.ttf` (by path) under `search`.
fn find_font(chosen: Option<&std::ffi::OsStr>, known: &[&str], search: &Path) -> Option<PathBuf> {
    if let Some(p) = chosen {
        return (p != "none").then(|| PathBuf::from(p));
    }
    if let Some(p) = known.iter().map(Path::new).find(|p| p.is_file()) {
        return Some(p.to_path_buf());
    }
    let mut found = Vec::new();
    collect_ttf(search, 4, &mut found);
    found.sort();
    found.into_iter().next()
}

fn collect_ttf(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let p = entry.path();
        if p.is_dir() && depth > 0 {
            collect_ttf(&p, depth - 1, out);
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("ttf")) {
            out.push(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure() -> Figure {
        Figure {
            title: "test".into(),
            x_label: "episode".into(),
            y_label: "return".into(),
            series: vec![
                Series {
                    label: "a".into(),
                    points: vec![(1.0, 2.0), (2.0, f64::NAN), (3.0, 5.0)],
                    band: vec![(1.0, 1.0, 3.0), (3.0, 4.0, 6.0)],
                    ..Series::default()
                },
                Series {
                    label: "b".into(),
                    points: vec![(1.0, 1.0), (3.0, 2.0)],
                    dashed: true,
                    color: 1,
                    ..Series::default()
                },
            ],
            reference: Some((10.0, "threshold".into())),
            x_range: None,
            y_range: None,
        }
    }

    #[test]
    fn ranges_cover_points_bands_and_reference_but_not_nan() {
        let ((x0, x1), (y0, y1)) = figure().ranges();
        assert_eq!((x0, x1), (1.0, 3.0));
        assert!(y0 < 1.0 && y1 > 10.0 && y1 < 11.0, "{y0} {y1}");
        assert_eq!(Figure::default().ranges(), ((0.0, 1.0), (0.0, 1.0)));
    }

    #[test]
    fn ticks_drop_needless_digits_and_group_thousands() {
        assert_eq!(tick(&1000.0), "1,000");
        assert_eq!(tick(&1_500_000.0), "1,500,000");
        assert_eq!(tick(&-2500.0), "-2,500");
        assert_eq!(tick(&950.0), "950");
        assert_eq!(tick(&0.0), "0");
        assert_eq!(tick(&1234.5), "1,234.5");
        assert_eq!(tick(&0.25), "0.25");
        assert_eq!(tick(&(0.1 + 0.2)), "0.3");
        assert_eq!(tick(&-0.0001), "0");
    }

    /// The polylines of an SVG: stroke colour and points.
    fn polylines(svg: &str) -> Vec<(String, Vec<(f64, f64)>)> {
        svg.split("<polyline")
            .skip(1)
            .map(|p| {
                let attr = |name: &str| {
                    let start = p.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
                    let len = p[start..].find('"').unwrap();
                    p[start..start + len].to_string()
                };
                let points = attr("points")
                    .split_whitespace()
                    .map(|xy| {
                        let (x, y) = xy.split_once(',').unwrap();
                        (x.parse().unwrap(), y.parse().unwrap())
                    })
                    .collect();
                (attr("stroke"), points)
            })
            .collect()
    }

    /// The x of the `<text>` element whose content is `label`.
    fn text_x(svg: &str, label: &str) -> f64 {
        svg.split("<text")
            .skip(1)
            .find_map(|t| {
                let (tag, rest) = t.split_once('>')?;
                let content = rest.split("</text>").next()?.trim();
                if content != label {
                    return None;
                }
                let x = tag.find(" x=\"")? + 4;
                let len = tag[x..].find('"')?;
                tag[x..x + len].parse().ok()
            })
            .unwrap_or_else(|| panic!("no text {label}"))
    }

    /// `fig` as [`Figure::write`] draws it.
    fn svg_of(fig: &Figure, name: &str) -> String {
        let path = std::env::temp_dir().join(format!("perch-{name}-{}.svg", std::process::id()));
        fig.write(&path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(path);
        svg
    }

    #[test]
    fn the_legend_is_beside_the_curves_not_over_them() {
        if font().ok().flatten().is_none() {
            return; // no font: no legend to place
        }
        let mut fig = figure();
        fig.series[0].label = "legend-a".into();
        fig.series[0].points = vec![(1.0, 2.0), (2.0, 4.0), (3.0, 5.0)];
        fig.series[1].label = "legend-b".into();
        fig.reference = Some((10.0, "legend-threshold".into()));
        let svg = svg_of(&fig, "legend");
        // The curves (three points: series a; the others are dashes or legend samples)
        // reach the plotting area's right edge; every legend entry starts right of it.
        let right = polylines(&svg)
            .iter()
            .filter(|(_, p)| p.len() >= 3)
            .flat_map(|(_, p)| p.iter().map(|&(x, _)| x))
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(right > 100.0, "{right}");
        for label in ["legend-a", "legend-b", "legend-threshold"] {
            let x = text_x(&svg, label);
            assert!(x > right, "{label} at x = {x}, the curves reach {right}");
        }
    }

    #[test]
    fn a_legend_of_hundreds_of_runs_stays_a_bounded_size() {
        let many = |n: usize| Figure {
            series: (0..n)
                .map(|i| Series {
                    label: format!("run {i}"),
                    points: vec![(0.0, 0.0), (1.0, 1.0)],
                    color: i,
                    ..Series::default()
                })
                .collect(),
            ..figure()
        };
        let legend = many(500).legend();
        assert_eq!(legend.len(), LEGEND_ROWS);
        let labels: Vec<&str> = legend.iter().map(|(l, _)| l.as_str()).collect();
        assert_eq!(labels[0], "run 0");
        assert_eq!(labels[LEGEND_ROWS - 3], format!("run {}", LEGEND_ROWS - 3));
        let rest = 500 - (LEGEND_ROWS - 2);
        assert_eq!(labels[LEGEND_ROWS - 2], format!("… and {rest} more runs"));
        assert!(legend[LEGEND_ROWS - 2].1.is_none());
        assert_eq!(labels[LEGEND_ROWS - 1], "threshold");
        let (w, h) = many(500).size(true);
        assert!(w < 2 * SIZE.0 && h < 2 * SIZE.1, "{w} x {h}");
        // Up to the limit every series has its entry.
        assert_eq!(many(LEGEND_ROWS - 1).legend().len(), LEGEND_ROWS);
        assert!(
            many(LEGEND_ROWS - 1)
                .legend()
                .iter()
                .all(|(_, s)| s.is_some())
        );
        assert_eq!(many(3).size(false), SIZE);
    }

    #[test]
    fn past_twenty_series_the_colours_repeat_dashed_then_dotted() {
        let colours: Vec<RGBColor> = (0..20).map(|i| line_style(i, false).0).collect();
        for (i, a) in colours.iter().enumerate() {
            for b in &colours[i + 1..] {
                let dist = [(a.0, b.0), (a.1, b.1), (a.2, b.2)]
                    .iter()
                    .map(|&(x, y)| (f64::from(x) - f64::from(y)).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(dist > 60.0, "{a:?} and {b:?} are {dist:.0} apart");
            }
        }
        assert_eq!(line_style(3, false), (PALETTE[3], Dash::Solid));
        assert_eq!(line_style(23, false), (PALETTE[3], Dash::Dashed));
        assert_eq!(line_style(43, false), (PALETTE[3], Dash::Dotted));
        assert_eq!(line_style(63, false), (PALETTE[3], Dash::Solid));
        // A series asked to be dashed stays apart from its solid twin.
        assert_eq!(line_style(3, true), (PALETTE[3], Dash::Dashed));
        assert_eq!(line_style(23, true), (PALETTE[3], Dash::Dotted));
    }

    #[test]
    fn lines_and_bands_are_clipped_to_the_axes() {
        let rect = (0.0, 10.0, 0.0, 10.0);
        // In, out through the top, back in: two pieces, cut at the edge.
        let pieces = clip_polyline(&[(0.0, 0.0), (5.0, 20.0), (10.0, 0.0)], rect);
        assert_eq!(
            pieces,
            vec![
                vec![(0.0, 0.0), (2.5, 10.0)],
                vec![(7.5, 10.0), (10.0, 0.0)]
            ]
        );
        assert!(clip_polyline(&[(-5.0, 20.0), (20.0, 20.0)], rect).is_empty());
        assert_eq!(
            clip_polyline(&[(1.0, 1.0), (2.0, f64::NAN), (3.0, 3.0)], rect),
            vec![vec![(1.0, 1.0), (3.0, 3.0)]]
        );
        let band = clip_polygon(&[(0.0, -5.0), (10.0, -5.0), (10.0, 5.0), (0.0, 5.0)], rect);
        assert!(band.iter().all(|&p| inside(p, rect)), "{band:?}");
        assert_eq!(band.len(), 4);
        assert!(clip_polygon(&[(20.0, 20.0), (30.0, 20.0), (30.0, 30.0)], rect).is_empty());
        // Drawn: with the y axis fixed at 0..10, a line up to 100 stays under the
        // reference line at the axis' top.
        let fig = Figure {
            series: vec![Series {
                label: "steep".into(),
                points: vec![(0.0, 0.0), (1.0, 100.0), (2.0, 0.0)],
                band: vec![(0.0, -50.0, 50.0), (2.0, -50.0, 50.0)],
                ..Series::default()
            }],
            reference: Some((10.0, "top".into())),
            y_range: Some((0.0, 10.0)),
            ..figure()
        };
        let svg = svg_of(&fig, "clipped");
        let lines = polylines(&svg);
        let top = lines
            .iter()
            .filter(|(c, _)| c == "#5A5A5A")
            .flat_map(|(_, p)| p.iter().map(|&(_, y)| y))
            .fold(f64::INFINITY, f64::min);
        let curve = lines.iter().filter(|(c, _)| c == "#1F77B4");
        let highest = curve
            .flat_map(|(_, p)| p.iter().map(|&(_, y)| y))
            .fold(f64::INFINITY, f64::min);
        assert!(
            top.is_finite() && (highest - top).abs() <= 1.0,
            "{highest} {top}"
        );
    }

    #[test]
    fn twenty_series_have_twenty_colours_and_the_reference_is_on_top() {
        let series: Vec<Series> = (0..20)
            .map(|i| Series {
                label: format!("s{i}"),
                points: vec![(0.0, i as f64), (1.0, i as f64 + 0.5), (2.0, i as f64)],
                color: i,
                ..Series::default()
            })
            .collect();
        let fig = Figure {
            series,
            reference: Some((10.0, "threshold".into())),
            ..figure()
        };
        let svg = svg_of(&fig, "colours");
        let lines = polylines(&svg);
        let curves: Vec<&(String, Vec<(f64, f64)>)> =
            lines.iter().filter(|(_, p)| p.len() == 3).collect();
        assert_eq!(curves.len(), 20);
        let mut colours: Vec<&str> = curves.iter().map(|(c, _)| c.as_str()).collect();
        colours.sort_unstable();
        colours.dedup();
        assert_eq!(colours.len(), 20, "{colours:?}");
        // The reference line's dashes come after every measured line.
        let last_curve = lines.iter().rposition(|(_, p)| p.len() == 3).unwrap();
        let reference = lines.iter().position(|(c, _)| c == "#5A5A5A").unwrap();
        assert!(reference > last_curve);
    }

    #[test]
    fn writes_svg_and_png_and_rejects_other_names() {
        let dir = std::env::temp_dir().join(format!("perch-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let [svg, png] = figure().write_svg_and_png(&dir.join("fig")).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.starts_with("<svg") && text.contains("threshold"));
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(matches!(
            figure().write(&dir.join("fig.pdf")),
            Err(Error::Plot { .. })
        ));
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn without_a_font_figures_are_drawn_without_text() {
        for text in [true, false] {
            if text && font().ok().flatten().is_none() {
                continue; // this machine has no font: only the text-less case can run
            }
            let mut svg = String::new();
            draw(
                &figure(),
                SVGBackend::with_string(&mut svg, SIZE).into_drawing_area(),
                text,
            )
            .unwrap();
            assert!(svg.contains("<polyline") || svg.contains("<path"), "{svg}");
            assert_eq!(svg.contains("<text"), text, "text: {text}");
        }
    }

    #[test]
    fn the_font_is_the_chosen_one_else_a_known_one_else_any_ttf() {
        let dir = std::env::temp_dir().join(format!("perch-font-{}", std::process::id()));
        let nested = dir.join("a/b");
        std::fs::create_dir_all(&nested).unwrap();
        let none = dir.join("nothing-here");
        // Nothing anywhere: no font (never an error).
        assert_eq!(find_font(None, &[], &none), None);
        assert_eq!(find_font(None, &["/no/such.ttf"], &dir), None);
        std::fs::write(nested.join("Z.ttf"), b"").unwrap();
        std::fs::write(nested.join("A.TTF"), b"").unwrap();
        std::fs::write(nested.join("readme.txt"), b"").unwrap();
        assert_eq!(find_font(None, &[], &dir), Some(nested.join("A.TTF")));
        let known = dir.join("known.ttf");
        std::fs::write(&known, b"").unwrap();
        let known_s = known.to_str().unwrap();
        assert_eq!(find_font(None, &[known_s], &dir), Some(known.clone()));
        let chosen = std::ffi::OsStr::new("/my/font.ttf");
        assert_eq!(
            find_font(Some(chosen), &[known_s], &dir),
            Some(PathBuf::from("/my/font.ttf"))
        );
        assert_eq!(find_font(Some("none".as_ref()), &[known_s], &dir), None);
        let _ = std::fs::remove_dir_all(dir);
    }
}
