//! 95 % intervals: percentile bootstrap intervals of censored medians and of P(sooner)
//! ([`median_interval`], [`sooner_interval`]), and the Student-t interval of a mean
//! ([`t_975`]) that the learning curves' bands use.
//!
//! Contracts:
//! - Bootstrap: [`RESAMPLES`] resamples of the runs with replacement (for P(sooner),
//!   each sample resampled on its own), the statistic of each, sorted, and the
//!   [`LOWER`]-th and [`UPPER`]-th of them (from 1) as the interval: the 2.5th and
//!   97.5th percentiles. Each interval draws from its own generator seeded with
//!   [`SEED`], so a cell depends on its data only and the page is the same bytes every
//!   time. A censored median orders after every value ([`stats::quantile_order`]), so an
//!   end of the interval that is a bound prints as one (`> n`).
//! - With one run the interval is that run's value at both ends; with none there is
//!   none.

use super::stats::{self, Obs, Quantile};
use super::text::quantile_text;
use rand::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

/// Resamples per interval.
pub const RESAMPLES: usize = 10_000;

/// The rank (from 1) of the interval's lower end among the sorted resampled statistics.
pub const LOWER: usize = RESAMPLES / 40 + 1;

/// The rank (from 1) of the interval's upper end.
pub const UPPER: usize = RESAMPLES - RESAMPLES / 40;

/// The generator seed of every interval.
pub const SEED: u64 = 18;

/// A uniform index below `n >= 1` (multiply-shift).
fn index(rng: &mut Pcg64, n: usize) -> usize {
    ((u128::from(rng.next_u64()) * n as u128) >> 64) as usize
}

/// `obs` resampled with replacement into `out`.
fn resample(rng: &mut Pcg64, obs: &[Obs], out: &mut Vec<Obs>) {
    out.clear();
    out.extend((0..obs.len()).map(|_| obs[index(rng, obs.len())]));
}

/// The 95 % percentile bootstrap interval of the censored median of `obs`.
pub fn median_interval(obs: &[Obs]) -> Option<(Quantile, Quantile)> {
    if obs.is_empty() {
        return None;
    }
    let mut rng = Pcg64::seed_from_u64(SEED);
    let mut draw = Vec::with_capacity(obs.len());
    let mut medians: Vec<Quantile> = (0..RESAMPLES)
        .filter_map(|_| {
            resample(&mut rng, obs, &mut draw);
            stats::quantile(&draw, 0.5)
        })
        .collect();
    medians.sort_by(stats::quantile_order);
    Some((medians[LOWER - 1], medians[UPPER - 1]))
}

/// The 95 % percentile bootstrap interval of P(a sooner than b) ([`stats::sooner`]).
pub fn sooner_interval(a: &[Obs], b: &[Obs]) -> Option<(f64, f64)> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let mut rng = Pcg64::seed_from_u64(SEED);
    let (mut da, mut db) = (Vec::with_capacity(a.len()), Vec::with_capacity(b.len()));
    let mut values: Vec<f64> = (0..RESAMPLES)
        .filter_map(|_| {
            resample(&mut rng, a, &mut da);
            resample(&mut rng, b, &mut db);
            stats::sooner(&da, &db)
        })
        .collect();
    values.sort_by(f64::total_cmp);
    Some((values[LOWER - 1], values[UPPER - 1]))
}

/// `[lo – hi]` of a median's interval, `—` without one.
pub fn median_interval_text(obs: &[Obs]) -> String {
    match median_interval(obs) {
        Some((lo, hi)) => format!(
            "[{} – {}]",
            quantile_text(Some(lo)),
            quantile_text(Some(hi))
        ),
        None => "—".into(),
    }
}

/// `0.96 [0.80 – 1.00]`: P(a sooner) with its interval, `—` without runs.
pub fn sooner_text(a: &[Obs], b: &[Obs]) -> String {
    match (stats::sooner(a, b), sooner_interval(a, b)) {
        (Some(p), Some((lo, hi))) => format!("{p:.2} [{lo:.2} – {hi:.2}]"),
        _ => "—".into(),
    }
}

/// The 97.5th percentile of Student's t with `df` degrees of freedom (`df >= 1`): the
/// half-width of a 95 % interval of a mean in standard errors. Tabulated to 3 decimals
/// for 1–30, then at 40, 60 and 120 (the value of the largest tabulated `df` not above
/// `df`, so the interval is never narrower than the exact one), 1.960 beyond.
pub fn t_975(df: usize) -> f64 {
    const SMALL: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => SMALL[df - 1],
        31..40 => SMALL[29],
        40..60 => 2.021,
        60..120 => 2.000,
        120..1000 => 1.980,
        _ => 1.960,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solved(v: &[f64]) -> Vec<Obs> {
        v.iter().map(|&x| Obs::solved(x)).collect()
    }

    /// A known sample: 1..=20. The bootstrap median of 20 values lies between order
    /// statistics 6 and 15 with probability above 95 % (binomial bounds), and the
    /// percentile interval is within that range, contains the sample median and is
    /// the same every time.
    #[test]
    fn the_bootstrap_interval_of_a_known_sample() {
        let x = solved(&(1..=20).map(f64::from).collect::<Vec<_>>());
        let (lo, hi) = median_interval(&x).unwrap();
        let (Quantile::Value(lo), Quantile::Value(hi)) = (lo, hi) else {
            panic!("{lo:?} {hi:?}");
        };
        assert!(
            (6.0..10.5).contains(&lo) && (10.5..=15.0).contains(&hi),
            "{lo} {hi}"
        );
        assert_eq!(
            median_interval(&x),
            Some((Quantile::Value(lo), Quantile::Value(hi)))
        );
        // One run: its value at both ends; none: no interval.
        let one = solved(&[7.0]);
        assert_eq!(
            median_interval(&one),
            Some((Quantile::Value(7.0), Quantile::Value(7.0)))
        );
        assert_eq!(median_interval(&[]), None);
        // Half the runs unsolved: the upper end is a bound.
        let mut half = solved(&[100.0, 200.0, 300.0]);
        half.extend([Obs::censored(3000.0); 3]);
        let (_, hi) = median_interval(&half).unwrap();
        assert!(matches!(hi, Quantile::Above(_)), "{hi:?}");
        assert!(median_interval_text(&half).ends_with("> 3,000]"));
    }

    #[test]
    fn the_interval_of_p_sooner_brackets_it() {
        let a = solved(&[1.0, 2.0, 3.0, 4.0, 5.0]);
        let b = solved(&[6.0, 7.0, 8.0, 9.0, 10.0]);
        assert_eq!(sooner_interval(&a, &b), Some((1.0, 1.0)));
        assert_eq!(sooner_text(&a, &b), "1.00 [1.00 – 1.00]");
        let c = solved(&[2.0, 4.0, 6.0, 8.0, 10.0]);
        let d = solved(&[1.0, 3.0, 5.0, 7.0, 9.0]);
        let p = stats::sooner(&c, &d).unwrap();
        let (lo, hi) = sooner_interval(&c, &d).unwrap();
        assert!(lo < p && p < hi && lo >= 0.0 && hi <= 1.0, "{lo} {p} {hi}");
        assert_eq!(sooner_text(&c, &[]), "—");
    }

    #[test]
    fn t_quantiles_fall_to_the_normal() {
        assert_eq!(t_975(1), 12.706);
        assert_eq!(t_975(9), 2.262);
        assert_eq!(t_975(35), 2.042);
        assert_eq!(t_975(5000), 1.960);
        assert!(t_975(0).is_infinite());
        let mut last = f64::INFINITY;
        for df in 1..2000 {
            assert!(t_975(df) <= last);
            last = t_975(df);
        }
    }
}
