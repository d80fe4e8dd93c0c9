//! How the page writes numbers: thousands separators, censored quantiles and
//! `median [IQR]` cells. Every function here is total (no input makes it panic).

use super::stats::{self, Obs, Quantile};

/// The plural ending for a count: `""` for one, `"s"` otherwise.
pub(super) fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

/// `1234.4` → `1,234`.
pub fn thousands(v: f64) -> String {
    let n = v.round() as i64;
    let digits = n.unsigned_abs().to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(',');
        }
        out.push(c);
    }
    if n < 0 { format!("-{out}") } else { out }
}

/// A p-value to three decimals, or `< 0.001` where three decimals would print `0.000`
/// (which would read as a p of zero); NaN as `—`.
pub(super) fn p_text(p: f64) -> String {
    if p.is_nan() {
        "—".into()
    } else if p < 0.0005 {
        "< 0.001".into()
    } else {
        format!("{p:.3}")
    }
}

/// The smallest p-value a test can give: to three decimals, or to two significant
/// digits below 0.001 (`1.1e-5`), so a bound is never printed as `0.000`.
pub(super) fn smallest_p_text(p: f64) -> String {
    if p > 0.0 && p < 0.001 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

pub(super) fn quantile_text(q: Option<Quantile>) -> String {
    match q {
        None => "—".into(),
        Some(Quantile::Value(v)) => thousands(v),
        Some(Quantile::Above(v)) => format!("> {}", thousands(v)),
    }
}

/// `median [q1–q3]` of censored times.
pub fn median_iqr(obs: &[Obs]) -> String {
    if obs.is_empty() {
        return "—".into();
    }
    format!(
        "{} [{} – {}]",
        quantile_text(stats::quantile(obs, 0.5)),
        quantile_text(stats::quantile(obs, 0.25)),
        quantile_text(stats::quantile(obs, 0.75))
    )
}
