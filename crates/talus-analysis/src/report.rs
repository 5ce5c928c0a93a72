//! report.html: self-contained, figures embedded as base64 PNG.

use crate::plot::Figure;
use crate::results::Details;
use crate::Summary;
use anyhow::{Context, Result};
use std::path::Path;

/// Standard base64 with padding.
pub(crate) fn base64(data: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut s = String::with_capacity(data.len().div_ceil(3) * 4);
    for ch in data.chunks(3) {
        let b = [ch[0], *ch.get(1).unwrap_or(&0), *ch.get(2).unwrap_or(&0)];
        let n = ((b[0] as u32) << 16) | ((b[1] as u32) << 8) | b[2] as u32;
        s.push(T[(n >> 18) as usize & 63] as char);
        s.push(T[(n >> 12) as usize & 63] as char);
        s.push(if ch.len() > 1 {
            T[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        s.push(if ch.len() > 2 {
            T[n as usize & 63] as char
        } else {
            '='
        });
    }
    s
}

pub(crate) fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

pub(crate) fn figure_html(dir: &Path, figs: &[Figure]) -> Result<String> {
    let mut h = String::new();
    for (stem, caption) in figs {
        let path = dir.join(format!("{stem}.png"));
        let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        h += &format!(
            "<figure><img alt=\"{}\" src=\"data:image/png;base64,{}\"><figcaption>{} (<code>{stem}.png</code>, <code>{stem}.svg</code>)</figcaption></figure>\n",
            html_escape(caption),
            base64(&bytes),
            html_escape(caption)
        );
    }
    Ok(h)
}

pub(crate) const STYLE: &str = "body{font-family:sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:4px 10px;text-align:left}\
th{background:#eee}figure{display:inline-block;margin:0.5em;vertical-align:top}figure img{max-width:100%}\
figcaption{font-size:0.9em;color:#444}code{background:#f4f4f4;padding:0 3px}";

pub(crate) fn write_report(dir: &Path, s: &Summary, det: &Details, figs: &[Figure]) -> Result<()> {
    let mut h = String::new();
    h += &format!("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>Talus analysis: {}</title><style>{STYLE}</style></head><body>\n", html_escape(&s.run));
    h += &format!(
        "<h1>Rheology of run <code>{}</code></h1>\n",
        html_escape(&s.run)
    );
    h += &format!(
        "<p>{} samples, standard errors from {} time blocks. Units: {} (lengths in {}, stresses in {}). d = {:.4} {}, ρ_p = {:.4} {}, g = {} {} ({}). \
         Analysis region: {:.4} {} along the surface centred at x = {:.4} {}; bins {:.4} {} thick normal to the surface. \
         Fits use the natural logarithm (log10 fits in <code>summary.json</code> under <code>fit_mu_log10</code>, <code>fit_phi_log10</code>).</p>\n",
        s.n_samples,
        det.n_blocks,
        det.units,
        det.length_unit,
        det.stress_unit,
        det.d,
        det.length_unit,
        det.rho_p,
        det.density_unit,
        det.gravity,
        det.acceleration_unit,
        html_escape(&det.gravity_source),
        det.region_length,
        det.length_unit,
        det.region_centre_x,
        det.length_unit,
        det.bin_thickness,
        det.length_unit
    );
    h += "<h2>Our numbers beside the paper's</h2>\n<table><tr><th>quantity</th><th>this run</th><th>paper</th></tr>\n";
    for (a, b, c) in s.rows() {
        h += &format!(
            "<tr><td>{}</td><td>{}</td><td>{}</td></tr>\n",
            html_escape(&a),
            html_escape(&b),
            html_escape(&c)
        );
    }
    h += "</table>\n";
    h += &format!(
        "<p>Cauchy check: fitted dσ_zz/dz_p = {:.4e} (expected ρ_b g cos θ = {:.4e}), dτ_xz/dz_p = {:.4e} (expected ρ_b g sin θ = {:.4e}), ρ_b = φ ρ_p with φ = {:.4} the mean over the {} fitted bins.</p>\n",
        det.sigma_zz_slope, det.sigma_zz_slope_expected, det.tau_xz_slope, det.tau_xz_slope_expected, det.cauchy_phi, det.cauchy_points
    );
    if let Some(n) = &det.rates_note {
        h += &format!("<p>Rates: {}</p>\n", html_escape(n));
    }
    h += "<h2>Figures</h2>\n";
    h += &figure_html(dir, figs)?;
    h += "</body></html>\n";
    let path = dir.join("report.html");
    std::fs::write(&path, h).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    #[test]
    fn base64_known() {
        assert_eq!(super::base64(b"Man"), "TWFu");
        assert_eq!(super::base64(b"Ma"), "TWE=");
        assert_eq!(super::base64(b"M"), "TQ==");
        assert_eq!(super::base64(b"hello world"), "aGVsbG8gd29ybGQ=");
    }
}
