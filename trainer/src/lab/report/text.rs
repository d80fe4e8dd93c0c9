//! How the page writes numbers: thousands separators, censored quantiles and
//! `median [IQR]` cells. Every function here is total (no input makes it panic).

use super::stats::{self, Obs, Quantile};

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
