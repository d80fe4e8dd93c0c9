//! Line figures for `perch report` and `perch plot`: named lines, each with an optional
//! shaded band (e.g. one standard error around a mean across seeds), drawn with `plotters` as SVG
//! or PNG.
//!
//! Invariants:
//! - A [`Figure`] is plain data; [`Figure::write`] draws it in the format its file
//!   extension names (`.svg` or `.png`), and the file is replaced atomically, so a reader
//!   never sees half a figure.
//! - Non-finite points (a NaN loss, an empty bin) are skipped, never drawn at an
//!   arbitrary place; the axes span every finite point, band and reference line.
//! - Text needs a TrueType/OpenType font (plotters lays out labels with it in both
//!   formats). The font is read once per process: `$PERCH_FONT` if set (`none`: no
//!   font), else the first of [`FONT_PATHS`] that exists, else any `.ttf` under
//!   `/usr/share/fonts` (`scripts/setup.sh` installs Debian's `fonts-dejavu-core`).
//! - A missing font never fails a figure: without one, figures are drawn without text
//!   (lines, bands and axes only) and [`font`] says so, so callers can warn. A font that
//!   `$PERCH_FONT` names but that cannot be read or parsed is an error: it was asked for.

use crate::error::Error;
use plotters::coord::Shift;
use plotters::prelude::*;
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

/// Figure size in pixels (SVG user units and PNG pixels alike).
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
    /// Index into the palette; series that share it share a colour.
    pub color: usize,
}

/// Where the legend goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Corner {
    /// Top left.
    #[default]
    UpperLeft,
    /// Top right.
    UpperRight,
    /// Bottom right (learning curves rise from the bottom left to the top right, and the
    /// solve threshold runs along the top).
    LowerRight,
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
    /// A dashed grey horizontal line at `y` with its legend text (e.g. the solve threshold).
    pub reference: Option<(f64, String)>,
    /// Legend position.
    pub legend: Corner,
}

/// The palette (Tableau 10): distinct on screen and in grey-scale print.
const PALETTE: [RGBColor; 10] = [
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
];

impl Figure {
    /// Draws the figure into `path`, as SVG or PNG by its extension.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        let fail = |why: String| Error::Plot {
            path: path.to_path_buf(),
            why,
        };
        let text = font().map_err(fail)?.is_some();
        match path.extension().and_then(|e| e.to_str()) {
            Some("svg") => {
                let mut svg = String::new();
                draw(
                    self,
                    SVGBackend::with_string(&mut svg, SIZE).into_drawing_area(),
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
                    BitMapBackend::new(&tmp, SIZE).into_drawing_area(),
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

    /// The axes' ranges: every finite point, band edge and the reference line, padded.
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
        if let Some((y, _)) = self.reference {
            ys.add(y);
        }
        (xs.padded(0.0), ys.padded(0.05))
    }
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

/// A tick label: integers without a fraction, others with up to three digits.
fn tick(v: &f64) -> String {
    if (v.round() - v).abs() < 1e-9 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Draws `fig` on `root`; `text: false` leaves out every caption, label and the legend
/// (plotters cannot lay out text without a font).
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
    let ((x0, x1), (y0, y1)) = fig.ranges();
    let mut builder = ChartBuilder::on(&root);
    builder.margin(14);
    if text {
        builder
            .caption(&fig.title, ("sans-serif", 22))
            .x_label_area_size(46)
            .y_label_area_size(64);
    } else {
        builder.x_label_area_size(4).y_label_area_size(4);
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?;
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
    mesh.draw().map_err(e)?;
    for s in &fig.series {
        let band: Vec<(f64, f64)> = s
            .band
            .iter()
            .filter(|(x, lo, hi)| x.is_finite() && lo.is_finite() && hi.is_finite())
            .map(|&(x, lo, _)| (x, lo))
            .chain(
                s.band
                    .iter()
                    .rev()
                    .filter(|(x, lo, hi)| x.is_finite() && lo.is_finite() && hi.is_finite())
                    .map(|&(x, _, hi)| (x, hi)),
            )
            .collect();
        if band.len() >= 3 {
            let color = PALETTE[s.color % PALETTE.len()].mix(0.18);
            chart
                .draw_series(std::iter::once(Polygon::new(band, color.filled())))
                .map_err(e)?;
        }
    }
    for s in &fig.series {
        let color = PALETTE[s.color % PALETTE.len()];
        let style = color.stroke_width(2);
        let points: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let drawn = if s.dashed {
            chart.draw_series(DashedLineSeries::new(points, 8, 5, style))
        } else {
            chart.draw_series(LineSeries::new(points, style))
        };
        let legend_dashed = s.dashed;
        drawn.map_err(e)?.label(&s.label).legend(move |(x, y)| {
            let end = if legend_dashed { x + 9 } else { x + 22 };
            PathElement::new(vec![(x, y), (end, y)], color.stroke_width(2))
        });
    }
    if let Some((y, label)) = &fig.reference {
        let grey = RGBColor(90, 90, 90).stroke_width(1);
        chart
            .draw_series(DashedLineSeries::new(vec![(x0, *y), (x1, *y)], 6, 4, grey))
            .map_err(e)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 9, y)], grey));
    }
    if text && (!fig.series.is_empty() || fig.reference.is_some()) {
        chart
            .configure_series_labels()
            .position(match fig.legend {
                Corner::UpperLeft => SeriesLabelPosition::UpperLeft,
                Corner::UpperRight => SeriesLabelPosition::UpperRight,
                Corner::LowerRight => SeriesLabelPosition::LowerRight,
            })
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)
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
            legend: Corner::UpperLeft,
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
    fn ticks_drop_needless_digits() {
        assert_eq!(tick(&1000.0), "1000");
        assert_eq!(tick(&0.25), "0.25");
        assert_eq!(tick(&(0.1 + 0.2)), "0.3");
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
