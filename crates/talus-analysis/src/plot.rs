//! Figures, PNG and SVG, drawn with plotters and the embedded DejaVu Sans font.

use crate::analyze::{Analysis, Bin};
use crate::geom::clip_to_box;
use crate::results::{fit_mu, fit_phi, fit_points, LogBase};
use crate::{AnalyzeOptions, Summary};
use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Registers the embedded font as "sans-serif" (once).
pub(crate) fn ensure_font() -> Result<()> {
    let mut ok = true;
    REGISTER.call_once(|| {
        ok = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok();
    });
    if !ok {
        return Err(anyhow!(
            "the embedded font assets/DejaVuSans.ttf could not be loaded"
        ));
    }
    Ok(())
}

fn pe<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing a figure: {e:?}")
}

/// Colours of successive series.
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Style {
    Points,
    LinePoints,
    Line,
    Dashed,
}

/// One data series.
#[derive(Clone, Debug)]
pub(crate) struct Series {
    pub label: Option<String>,
    pub pts: Vec<(f64, f64)>,
    /// Standard errors of y (empty for none).
    pub err: Vec<f64>,
    pub color: RGBColor,
    pub style: Style,
}

/// An x-y plot.
#[derive(Clone, Debug, Default)]
pub(crate) struct XyPlot {
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub series: Vec<Series>,
    /// Vertical dotted lines at x with a legend label.
    pub vlines: Vec<(f64, String)>,
    pub logx: bool,
    pub logy: bool,
    /// Where the legend goes (default upper right).
    pub legend: Legend,
}

/// Legend corner.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) enum Legend {
    #[default]
    UpperRight,
    UpperLeft,
    LowerLeft,
    LowerRight,
}

fn range_of(vals: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let v: Vec<f64> = vals
        .filter(|x| x.is_finite() && (!log || *x > 0.0))
        .collect();
    if v.is_empty() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    let (mut a, mut b) = (
        v.iter().copied().fold(f64::INFINITY, f64::min),
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    if log {
        if b <= a * 1.0001 {
            a /= 2.0;
            b *= 2.0;
        }
        let f = (b / a).powf(0.05);
        (a / f, b * f)
    } else {
        if b - a <= 1e-12 * a.abs().max(b.abs()).max(1e-300) {
            let s = if a == 0.0 { 1.0 } else { 0.1 * a.abs() };
            a -= s;
            b += s;
        }
        let p = 0.05 * (b - a);
        (a - p, b + p)
    }
}

/// A tick label: up to 4 significant digits, no float noise.
fn tick(v: &f64) -> String {
    let v = *v;
    if v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A tick label on a log axis: only at 1, 2 and 5 times a power of ten.
fn tick_log(v: &f64) -> String {
    let m = *v / 10f64.powf(v.log10().floor());
    if [1.0, 2.0, 5.0, 10.0]
        .iter()
        .any(|k| (m - k).abs() < 1e-6 * k)
    {
        tick(v)
    } else {
        String::new()
    }
}

fn draw_xy<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &XyPlot) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(pe)?;
    let finite = |s: &&Series| !s.pts.is_empty();
    let xs = p
        .series
        .iter()
        .filter(finite)
        .flat_map(|s| s.pts.iter().map(|q| q.0))
        .chain(p.vlines.iter().map(|v| v.0));
    let (mut x0, x1) = range_of(xs, p.logx);
    if p.logx {
        // start at a decade so that the axis has labels below the first one
        x0 = 0.999 * 10f64.powf(x0.log10().floor());
    }
    let ys = p.series.iter().flat_map(|s| {
        s.pts.iter().enumerate().flat_map(move |(k, q)| {
            let e = s
                .err
                .get(k)
                .copied()
                .filter(|e| e.is_finite())
                .unwrap_or(0.0);
            [q.1 - e, q.1 + e]
        })
    });
    let ys: Vec<f64> = ys.collect();
    let (y0, y1) = if p.logy {
        // error bars below zero do not stretch a log axis
        range_of(
            p.series
                .iter()
                .flat_map(|s| s.pts.iter().map(|q| q.1))
                .chain(ys.iter().copied().filter(|y| *y > 0.0)),
            true,
        )
    } else {
        range_of(ys.into_iter(), false)
    };
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(p.xlabel.as_str())
                .y_desc(p.ylabel.as_str())
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 17))
                .light_line_style(RGBColor(235, 235, 235))
                .x_label_formatter(if p.logx { &tick_log } else { &tick })
                .y_label_formatter(if p.logy { &tick_log } else { &tick })
                .x_labels(if p.logx { 30 } else { 10 })
                .y_labels(if p.logy { 30 } else { 10 })
                .draw()
                .map_err(pe)?;
            let mut any_label = false;
            for s in &p.series {
                let ok = |q: &(f64, f64)| {
                    q.0.is_finite()
                        && q.1.is_finite()
                        && (!p.logx || q.0 > 0.0)
                        && (!p.logy || q.1 > 0.0)
                };
                let pts: Vec<(f64, f64)> = s.pts.iter().copied().filter(ok).collect();
                if pts.is_empty() {
                    continue;
                }
                let color = s.color;
                if !s.err.is_empty() {
                    let bars: Vec<Vec<(f64, f64)>> = s
                        .pts
                        .iter()
                        .zip(&s.err)
                        .filter(|(q, e)| ok(q) && e.is_finite() && **e > 0.0)
                        .map(|(q, e)| {
                            let lo = if p.logy { (q.1 - e).max(y0) } else { q.1 - e };
                            vec![(q.0, lo), (q.0, q.1 + e)]
                        })
                        .collect();
                    chart
                        .draw_series(
                            bars.into_iter()
                                .map(|b| PathElement::new(b, color.mix(0.7).stroke_width(1))),
                        )
                        .map_err(pe)?;
                }
                let anno = match s.style {
                    Style::Points => chart
                        .draw_series(pts.iter().map(|&q| Circle::new(q, 3, color.filled())))
                        .map_err(pe)?,
                    Style::LinePoints => {
                        chart
                            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(1)))
                            .map_err(pe)?;
                        chart
                            .draw_series(pts.iter().map(|&q| Circle::new(q, 3, color.filled())))
                            .map_err(pe)?
                    }
                    Style::Line => chart
                        .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                        .map_err(pe)?,
                    Style::Dashed => chart
                        .draw_series(DashedLineSeries::new(
                            pts.clone(),
                            8,
                            5,
                            color.stroke_width(2),
                        ))
                        .map_err(pe)?,
                };
                if let Some(l) = &s.label {
                    any_label = true;
                    let st = s.style;
                    anno.label(l.as_str()).legend(
                        move |(x, y)| -> DynElement<'static, DB, (i32, i32)> {
                            match st {
                                Style::Points | Style::LinePoints => {
                                    Circle::new((x + 10, y), 4, color.filled()).into_dyn()
                                }
                                _ => PathElement::new(
                                    vec![(x, y), (x + 20, y)],
                                    color.stroke_width(2),
                                )
                                .into_dyn(),
                            }
                        },
                    );
                }
            }
            for (x, label) in &p.vlines {
                let anno = chart
                    .draw_series(DashedLineSeries::new(
                        vec![(*x, y0), (*x, y1)],
                        3,
                        4,
                        BLACK.stroke_width(1),
                    ))
                    .map_err(pe)?;
                if !label.is_empty() {
                    any_label = true;
                    anno.label(label.as_str()).legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1))
                    });
                }
            }
            if any_label {
                chart
                    .configure_series_labels()
                    .position(match p.legend {
                        Legend::UpperRight => SeriesLabelPosition::UpperRight,
                        Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
                        Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
                        Legend::LowerRight => SeriesLabelPosition::LowerRight,
                    })
                    .label_font(("sans-serif", 14))
                    .background_style(WHITE.mix(0.85))
                    .border_style(RGBColor(160, 160, 160))
                    .draw()
                    .map_err(pe)?;
            }
        }};
    }
    let mut b = ChartBuilder::on(root);
    b.caption(p.title.as_str(), ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80);
    match (p.logx, p.logy) {
        (false, false) => body!(b.build_cartesian_2d(x0..x1, y0..y1).map_err(pe)?),
        (true, false) => body!(b
            .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
            .map_err(pe)?),
        (false, true) => body!(b
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(pe)?),
        (true, true) => body!(b
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(pe)?),
    }
    Ok(())
}

/// Writes `name.png` and `name.svg`.
pub(crate) fn save_xy(dir: &Path, name: &str, p: &XyPlot) -> Result<()> {
    ensure_font()?;
    let png = dir.join(format!("{name}.png"));
    {
        let root = BitMapBackend::new(&png, (800, 600)).into_drawing_area();
        draw_xy(&root, p)?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e:?}", png.display()))?;
    }
    let svg = dir.join(format!("{name}.svg"));
    {
        let root = SVGBackend::new(&svg, (800, 600)).into_drawing_area();
        draw_xy(&root, p)?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e:?}", svg.display()))?;
    }
    Ok(())
}

/// A colour map of cell values over the x-z plane, with overlays.
#[derive(Clone, Debug, Default)]
pub(crate) struct MapPlot {
    pub title: String,
    pub bar_label: String,
    pub x0: f64,
    pub dx: f64,
    pub nx: usize,
    pub z0: f64,
    pub dz: f64,
    pub nz: usize,
    pub values: Vec<f64>,
    pub z_max: f64,
    pub log: bool,
    pub gray: bool,
    /// Closed polygon drawn in green (the analysis region).
    pub region: Vec<(f64, f64)>,
    /// Dashed line (the fitted surface).
    pub surface: Vec<(f64, f64)>,
    /// Lines drawn in dark blue.
    pub lines: Vec<Vec<(f64, f64)>>,
    /// Length unit for the axes.
    pub unit: String,
}

fn viridis(t: f64) -> RGBColor {
    const C: [(f64, f64, f64); 9] = [
        (68.0, 1.0, 84.0),
        (71.0, 44.0, 122.0),
        (59.0, 81.0, 139.0),
        (44.0, 113.0, 142.0),
        (33.0, 144.0, 141.0),
        (39.0, 173.0, 129.0),
        (92.0, 200.0, 99.0),
        (170.0, 220.0, 50.0),
        (253.0, 231.0, 37.0),
    ];
    let t = t.clamp(0.0, 1.0) * 8.0;
    let k = (t.floor() as usize).min(7);
    let f = t - k as f64;
    let (a, b) = (C[k], C[k + 1]);
    RGBColor(
        (a.0 + f * (b.0 - a.0)) as u8,
        (a.1 + f * (b.1 - a.1)) as u8,
        (a.2 + f * (b.2 - a.2)) as u8,
    )
}

fn map_color(p: &MapPlot, v: f64, lo: f64, hi: f64) -> RGBColor {
    let t = if p.log {
        (v.ln() - lo.ln()) / (hi.ln() - lo.ln())
    } else {
        (v - lo) / (hi - lo)
    };
    if p.gray {
        let g = (235.0 - 150.0 * t.clamp(0.0, 1.0)) as u8;
        RGBColor(g, g, g)
    } else {
        viridis(t)
    }
}

fn value_range(p: &MapPlot) -> (f64, f64) {
    let mut v: Vec<f64> = p
        .values
        .iter()
        .copied()
        .filter(|x| x.is_finite() && (!p.log || *x > 0.0))
        .collect();
    if v.is_empty() {
        return if p.log { (0.01, 1.0) } else { (0.0, 1.0) };
    }
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    // robust ends: 1st and 99th percentiles for log scales, full range otherwise
    let (mut lo, mut hi) = if p.log {
        (v[v.len() / 100], v[(v.len() * 99) / 100])
    } else {
        (v[0], v[v.len() - 1])
    };
    if hi <= lo {
        if p.log {
            lo /= 2.0;
            hi *= 2.0;
        } else {
            hi = lo + 1.0;
        }
    }
    (lo, hi)
}

fn draw_map<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &MapPlot) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(pe)?;
    let (w, _) = root.dim_in_pixel();
    let (main, bar) = root.split_horizontally(w as i32 - 140);
    let (lo, hi) = value_range(p);
    let xe = (p.x0, p.x0 + p.nx as f64 * p.dx);
    let ze = (p.z0, p.z_max.max(p.z0 + p.dz));
    let mut chart = ChartBuilder::on(&main)
        .caption(p.title.as_str(), ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(xe.0..xe.1, ze.0..ze.1)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(format!("x ({})", p.unit))
        .y_desc(format!("z ({})", p.unit))
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(pe)?;
    let mut cells = Vec::new();
    for j in 0..p.nz {
        let za = p.z0 + j as f64 * p.dz;
        if za >= ze.1 {
            break;
        }
        for i in 0..p.nx {
            let v = p.values[j * p.nx + i];
            if !v.is_finite() || (p.log && v <= 0.0) {
                continue;
            }
            let xa = p.x0 + i as f64 * p.dx;
            cells.push(Rectangle::new(
                [(xa, za), (xa + p.dx, (za + p.dz).min(ze.1))],
                map_color(p, v, lo, hi).filled(),
            ));
        }
    }
    chart.draw_series(cells).map_err(pe)?;
    for l in &p.lines {
        let pts: Vec<(f64, f64)> = l.iter().copied().filter(|q| q.1 <= ze.1).collect();
        chart
            .draw_series(LineSeries::new(pts, RGBColor(20, 40, 140).stroke_width(1)))
            .map_err(pe)?;
    }
    if !p.surface.is_empty() {
        chart
            .draw_series(DashedLineSeries::new(
                p.surface.clone(),
                6,
                4,
                RED.stroke_width(2),
            ))
            .map_err(pe)?;
    }
    if !p.region.is_empty() {
        let mut poly = p.region.clone();
        poly.push(p.region[0]);
        chart
            .draw_series(LineSeries::new(poly, RGBColor(0, 200, 0).stroke_width(2)))
            .map_err(pe)?;
    }
    // colour bar
    let mut b = ChartBuilder::on(&bar);
    b.margin_top(40)
        .margin_bottom(50)
        .margin_left(5)
        .set_label_area_size(LabelAreaPosition::Right, 95);
    macro_rules! bar_body {
        ($c:expr) => {{
            let mut c = $c;
            c.configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .y_desc(p.bar_label.as_str())
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 14))
                .draw()
                .map_err(pe)?;
            let n = 100;
            let rects: Vec<_> = (0..n)
                .map(|k| {
                    let (ta, tb) = (k as f64 / n as f64, (k + 1) as f64 / n as f64);
                    let val = |t: f64| {
                        if p.log {
                            (lo.ln() + t * (hi.ln() - lo.ln())).exp()
                        } else {
                            lo + t * (hi - lo)
                        }
                    };
                    Rectangle::new(
                        [(0.0, val(ta)), (1.0, val(tb))],
                        map_color(p, val(0.5 * (ta + tb)), lo, hi).filled(),
                    )
                })
                .collect();
            c.draw_series(rects).map_err(pe)?;
        }};
    }
    if p.log {
        bar_body!(b
            .build_cartesian_2d(0.0..1.0, (lo..hi).log_scale())
            .map_err(pe)?);
    } else {
        bar_body!(b.build_cartesian_2d(0.0..1.0, lo..hi).map_err(pe)?);
    }
    Ok(())
}

/// Writes `name.png` and `name.svg` of a map.
pub(crate) fn save_map(dir: &Path, name: &str, p: &MapPlot) -> Result<()> {
    ensure_font()?;
    let xe = p.nx as f64 * p.dx;
    let ze = (p.z_max - p.z0).max(p.dz);
    let w = 1100u32;
    let h = ((w - 220) as f64 * ze / xe + 120.0).clamp(320.0, 900.0) as u32;
    let png = dir.join(format!("{name}.png"));
    {
        let root = BitMapBackend::new(&png, (w, h)).into_drawing_area();
        draw_map(&root, p)?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e:?}", png.display()))?;
    }
    let svg = dir.join(format!("{name}.svg"));
    {
        let root = SVGBackend::new(&svg, (w, h)).into_drawing_area();
        draw_map(&root, p)?;
        root.present()
            .map_err(|e| anyhow!("writing {}: {e:?}", svg.display()))?;
    }
    Ok(())
}

/// A figure written for the report: file stem and caption.
pub(crate) type Figure = (String, String);

fn profile_series(
    bins: &[Bin],
    d: f64,
    y: impl Fn(&Bin) -> (f64, f64),
    with_err: bool,
    color: RGBColor,
    label: Option<String>,
) -> Series {
    let shown: Vec<&Bin> = bins
        .iter()
        .filter(|b| b.phi.is_finite() && b.phi > 0.05 && b.inside > 0.5)
        .collect();
    let pts = shown.iter().map(|b| (b.z / d, y(b).0)).collect();
    let err = if with_err {
        shown.iter().map(|b| y(b).1).collect()
    } else {
        Vec::new()
    };
    Series {
        label,
        pts,
        err,
        color,
        style: Style::LinePoints,
    }
}

/// The depth-profile figures of one or more runs (`runs`: label, bins, d); the Cauchy lines
/// (`cauchy`: phi rho_p g cos, phi rho_p g sin per unit length) for one run.
pub(crate) fn profile_figures(
    dir: &Path,
    runs: &[(String, &[Bin], f64)],
    depth09: Option<f64>,
    cauchy: Option<(f64, f64)>,
    unit_len: &str,
    unit_stress: &str,
    prefix: &str,
) -> Result<Vec<Figure>> {
    let mut figs = Vec::new();
    let many = runs.len() > 1;
    let vl: Vec<(f64, String)> = depth09
        .map(|z| vec![(z, "I = 0.09".to_string())])
        .unwrap_or_default();
    let label = |k: usize| if many { Some(runs[k].0.clone()) } else { None };
    type Getter = fn(&Bin) -> (f64, f64);
    let specs: [(&str, &str, String, Getter, bool, bool, bool); 6] = [
        (
            "velocity",
            "(a) mean velocity v_xp",
            format!("v_xp ({unit_len}/s)"),
            |b| (b.v_xp, b.v_xp_se),
            true,
            false,
            true,
        ),
        (
            "log_velocity",
            "(b) mean velocity, log scale",
            format!("v_xp ({unit_len}/s)"),
            |b| (b.v_xp, b.v_xp_se),
            true,
            true,
            true,
        ),
        (
            "shear_rate",
            "(c) shear rate",
            "shear rate -dv_xp/dz_p (1/s)".to_string(),
            |b| (b.shear_rate, b.shear_rate_se),
            false,
            false,
            true,
        ),
        (
            "phi",
            "(d) volume fraction",
            "φ".to_string(),
            |b| (b.phi, b.phi_se),
            false,
            false,
            true,
        ),
        (
            "tau_xz",
            "(e) shear stress",
            format!("τ_xz ({unit_stress})"),
            |b| (b.tau_xz, b.tau_xz_se),
            true,
            false,
            false,
        ),
        (
            "sigma_zz",
            "(f) normal stress",
            format!("σ_zz ({unit_stress})"),
            |b| (b.sigma_zz, b.sigma_zz_se),
            true,
            false,
            false,
        ),
    ];
    for (name, title, ylabel, get, err, logy, mark) in specs {
        let mut series: Vec<Series> = runs
            .iter()
            .enumerate()
            .map(|(k, (_, bins, d))| {
                profile_series(bins, *d, get, err, PALETTE[k % PALETTE.len()], label(k))
            })
            .collect();
        if let (Some((cs, ct)), false) = (cauchy, many) {
            let (bins, d) = (runs[0].1, runs[0].2);
            let slope = if name == "sigma_zz" {
                Some(cs)
            } else if name == "tau_xz" {
                Some(ct)
            } else {
                None
            };
            if let Some(sl) = slope {
                let zmax = bins
                    .iter()
                    .filter(|b| b.valid)
                    .map(|b| b.z)
                    .fold(0.0, f64::max);
                series.push(Series {
                    label: Some("Cauchy: ρ_b g z_p (cos θ, sin θ)".into()),
                    pts: vec![(0.0, 0.0), (zmax / d, sl * zmax)],
                    err: vec![],
                    color: BLACK,
                    style: Style::Dashed,
                });
            }
        }
        let p = XyPlot {
            title: title.into(),
            xlabel: "depth z_p / d".into(),
            ylabel,
            series,
            vlines: if mark && !many { vl.clone() } else { vec![] },
            logx: false,
            logy,
            legend: match name {
                "tau_xz" | "sigma_zz" => Legend::UpperLeft,
                "phi" => Legend::LowerRight,
                _ => Legend::UpperRight,
            },
        };
        let stem = format!("{prefix}{name}");
        save_xy(dir, &stem, &p)?;
        figs.push((stem, format!("{title} against depth")));
    }
    Ok(figs)
}

/// mu(I) and phi(I) with the fit lines (natural log), for the points of one or more runs.
pub(crate) fn rheology_figures(
    dir: &Path,
    runs: &[(String, &[Bin])],
    imax: f64,
    plateau: Option<f64>,
) -> Result<Vec<Figure>> {
    let many = runs.len() > 1;
    let mut all_pts = Vec::new();
    let mut mu_series = Vec::new();
    let mut phi_series = Vec::new();
    for (k, (label, bins)) in runs.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let shown: Vec<&Bin> = bins
            .iter()
            .filter(|b| b.valid && b.inertial > 0.0 && b.inertial.is_finite())
            .collect();
        let lab = if many {
            Some(label.clone())
        } else {
            Some("bins".into())
        };
        mu_series.push(Series {
            label: lab.clone(),
            pts: shown.iter().map(|b| (b.inertial, b.mu)).collect(),
            err: vec![],
            color: c,
            style: Style::Points,
        });
        phi_series.push(Series {
            label: lab,
            pts: shown.iter().map(|b| (b.inertial, b.phi)).collect(),
            err: vec![],
            color: c,
            style: Style::Points,
        });
        all_pts.extend(fit_points(bins, imax));
    }
    let imin = all_pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let line = |f: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
        if !imin.is_finite() {
            return vec![];
        }
        (0..=40)
            .map(|k| imin * (imax / imin).powf(k as f64 / 40.0))
            .map(|i| (i, f(i)))
            .collect()
    };
    let (fm, _) = fit_mu(&all_pts, LogBase::E);
    let (fp, _) = fit_phi(&all_pts, LogBase::E);
    let pooled = if many { "pooled fit" } else { "fit" };
    if fm.mu0.is_finite() {
        mu_series.push(Series {
            label: Some(format!(
                "{pooled}: μ = {:.3} + {:.4} ln I",
                fm.mu0, fm.alpha
            )),
            pts: line(&|i| fm.mu0 + fm.alpha * i.ln()),
            err: vec![],
            color: BLACK,
            style: Style::Line,
        });
        mu_series.push(Series {
            label: Some("paper: μ = 0.38 + 0.0012 log I (drawn with ln)".into()),
            pts: line(&|i| 0.38 + 0.0012 * i.ln()),
            err: vec![],
            color: RGBColor(120, 120, 120),
            style: Style::Dashed,
        });
    }
    if let Some(mp) = plateau.filter(|m| m.is_finite()) {
        mu_series.push(Series {
            label: Some(format!("plateau {mp:.3} (I < 0.09)")),
            pts: line(&|_| mp),
            err: vec![],
            color: RGBColor(0, 150, 0),
            style: Style::Dashed,
        });
    }
    if fp.phi0.is_finite() {
        phi_series.push(Series {
            label: Some(format!(
                "{pooled}: φ = {:.3} - {:.4} ln I",
                fp.phi0, fp.beta
            )),
            pts: line(&|i| fp.phi0 - fp.beta * i.ln()),
            err: vec![],
            color: BLACK,
            style: Style::Line,
        });
        phi_series.push(Series {
            label: Some("paper: φ = 0.598 - 0.0049 log I (drawn with ln)".into()),
            pts: line(&|i| 0.598 - 0.0049 * i.ln()),
            err: vec![],
            color: RGBColor(120, 120, 120),
            style: Style::Dashed,
        });
    }
    let cut = vec![(imax, format!("I = {imax}"))];
    save_xy(
        dir,
        "mu_I",
        &XyPlot {
            title: "friction coefficient against inertial number".into(),
            xlabel: "I".into(),
            ylabel: "μ = τ_xz / σ_zz".into(),
            series: mu_series,
            vlines: cut.clone(),
            logx: true,
            logy: false,
            legend: Legend::UpperLeft,
        },
    )?;
    save_xy(
        dir,
        "phi_I",
        &XyPlot {
            title: "volume fraction against inertial number".into(),
            xlabel: "I".into(),
            ylabel: "φ".into(),
            series: phi_series,
            vlines: cut,
            logx: true,
            logy: false,
            legend: Legend::LowerLeft,
        },
    )?;
    Ok(vec![
        (
            "mu_I".into(),
            "μ(I) with the fit for I < 0.1 (natural log)".into(),
        ),
        (
            "phi_I".into(),
            "φ(I) with the fit for I < 0.1 (natural log)".into(),
        ),
    ])
}

/// All figures of one run.
pub(crate) fn run_figures(
    dir: &Path,
    a: &Analysis,
    s: &Summary,
    opts: &AnalyzeOptions,
) -> Result<Vec<Figure>> {
    let d = a.ctx.d;
    let u = &a.ctx.info.units;
    let rho_g = a.ctx.rho_p * a.ctx.info.gravity;
    let valid: Vec<&Bin> = a.bins.iter().filter(|b| b.valid).collect();
    let phi_mean = if valid.is_empty() {
        0.6
    } else {
        valid.iter().map(|b| b.phi).sum::<f64>() / valid.len() as f64
    };
    let cauchy = (
        phi_mean * rho_g * a.surface.theta.cos(),
        phi_mean * rho_g * a.surface.theta.sin(),
    );
    let depth09 = s.depth_i_009_d;
    let mut figs = profile_figures(
        dir,
        &[(a.ctx.info.name.clone(), &a.bins, d)],
        depth09,
        Some(cauchy),
        u.length(),
        u.stress(),
        "",
    )?;
    figs.extend(rheology_figures(
        dir,
        &[(a.ctx.info.name.clone(), &a.bins)],
        opts.fit_max_inertial,
        Some(s.mu_plateau),
    )?);
    // maps
    let f = &a.fields;
    let g = &f.grid;
    let res = &a.opts_resolved;
    let zmax_bins = a
        .bins
        .iter()
        .filter(|b| b.inside > 0.0)
        .map(|b| b.z_bottom)
        .fold(0.0, f64::max);
    let corners: Vec<[f64; 2]> = [
        (-0.5 * res.length, 0.0),
        (0.5 * res.length, 0.0),
        (0.5 * res.length, zmax_bins),
        (-0.5 * res.length, zmax_bins),
    ]
    .iter()
    .map(|&(uu, w)| {
        let (x, z) = a.frame.to_xz(uu, w);
        [x, z]
    })
    .collect();
    let region: Vec<(f64, f64)> = clip_to_box(
        &corners,
        [a.ctx.lo[0], a.ctx.lo[2]],
        [a.ctx.hi[0], a.ctx.hi[2]],
    )
    .into_iter()
    .map(|p| (p[0], p[1]))
    .collect();
    let (xa, xb) = (g.u0, g.u0 + g.nu as f64 * g.du);
    let surf = vec![
        (xa, a.surface.fit.intercept + a.surface.fit.slope * xa),
        (xb, a.surface.fit.intercept + a.surface.fit.slope * xb),
    ];
    let surf: Vec<(f64, f64)> = surf.into_iter().filter(|q| q.1.is_finite()).collect();
    let base = MapPlot {
        x0: g.u0,
        dx: g.du,
        nx: g.nu,
        z0: g.w0,
        dz: g.dw,
        nz: g.nw,
        z_max: f.z_top,
        region: region.clone(),
        surface: surf.clone(),
        unit: u.length().into(),
        ..Default::default()
    };
    let maps: [(&str, &str, String, &Vec<f64>, bool); 3] = [
        (
            "map_speed",
            "mean speed |v|",
            format!("|v| ({}/s)", u.length()),
            &f.speed,
            false,
        ),
        (
            "map_inertial",
            "inertial number I",
            "I (log scale)".to_string(),
            &f.inertial,
            true,
        ),
        (
            "map_phi",
            "volume fraction φ",
            "φ".to_string(),
            &f.phi,
            false,
        ),
    ];
    for (name, title, bar, vals, log) in maps {
        let p = MapPlot {
            title: format!("{title} (green: analysis region, red: fitted surface)"),
            bar_label: bar,
            values: vals.clone(),
            log,
            ..base.clone()
        };
        save_map(dir, name, &p)?;
        figs.push((name.into(), format!("map of {title}")));
    }
    let p = MapPlot {
        title: "streamlines of the mean velocity".into(),
        bar_label: "φ".into(),
        values: f.phi.clone(),
        gray: true,
        lines: a.streamlines.clone(),
        ..base
    };
    save_map(dir, "streamlines", &p)?;
    figs.push((
        "streamlines".into(),
        "streamlines of the mean velocity field over the volume fraction".into(),
    ));
    Ok(figs)
}
