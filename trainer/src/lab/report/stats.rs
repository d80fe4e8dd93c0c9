//! Statistics of times-to-solve with right-censoring: quantiles and a two-sample rank
//! test.
//!
//! A run that never solved is *censored*: all we know is that it would have needed more
//! than the episodes (or steps) it had. Conventions:
//! - Order: every censored observation ranks after every solved one whose value is not
//!   above its censoring point (it needed more than that), and two censored ones are
//!   tied. With one common limit for all runs, as in a grid, censored runs simply rank
//!   last, tied with each other.
//! - Quantiles are R's type 7 (linear between order statistics) over that order. A
//!   quantile that leans on a censored observation is only a lower bound, reported as
//!   [`Quantile::Above`] with the bound computed as if censored values equalled their
//!   censoring points.
//! - The test is Gehan's generalised Wilcoxon (Mann–Whitney) test: pair score `+1` when
//!   the first sample's run is certainly sooner, `-1` when certainly later, `0` when tied
//!   or undecidable; `W` is the sum over all cross pairs. Its null distribution is the
//!   permutation distribution of `W` over the pooled runs: enumerated exactly when there
//!   are at most [`EXACT_MAX`] splits, otherwise the normal approximation with Mantel's
//!   variance `n1 n2 / (N (N - 1)) * sum U_i^2`, which carries the tie correction. With
//!   no censoring it is the Mann–Whitney test (`W = U1 - U2`).

/// One time-to-solve: the value, and whether the run was cut off before solving.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obs {
    /// Episodes (or steps) to solve; if censored, the episodes (steps) it ran.
    pub value: f64,
    /// The run never solved.
    pub censored: bool,
}

impl Obs {
    /// A solved run.
    pub fn solved(value: f64) -> Self {
        Self {
            value,
            censored: false,
        }
    }

    /// An unsolved run that stopped at `limit`.
    pub fn censored(limit: f64) -> Self {
        Self {
            value: limit,
            censored: true,
        }
    }
}

/// A quantile of censored data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Quantile {
    /// Exactly this value.
    Value(f64),
    /// Larger than this bound (it depends on runs that did not solve).
    Above(f64),
}

/// Sorts by the censored order of the module doc (solved by value, then censored).
fn ordered(obs: &[Obs]) -> Vec<Obs> {
    let mut v = obs.to_vec();
    v.sort_by(|a, b| {
        (a.censored, a.value)
            .partial_cmp(&(b.censored, b.value))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    v
}

/// The `p` quantile (type 7); `None` for no observations.
pub fn quantile(obs: &[Obs], p: f64) -> Option<Quantile> {
    let v = ordered(obs);
    let last = v.len().checked_sub(1)?;
    let h = last as f64 * p.clamp(0.0, 1.0);
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    let frac = h - lo as f64;
    let value = v[lo].value + frac * (v[hi].value - v[lo].value);
    let leans_on_censored = v[lo].censored || (frac > 0.0 && v[hi].censored);
    Some(if leans_on_censored {
        Quantile::Above(value)
    } else {
        Quantile::Value(value)
    })
}

/// `+1` if `a` certainly comes sooner than `b`, `-1` if certainly later, else `0`.
pub(super) fn score(a: Obs, b: Obs) -> i64 {
    match (a.censored, b.censored) {
        (false, false) => match a.value.partial_cmp(&b.value) {
            Some(std::cmp::Ordering::Less) => 1,
            Some(std::cmp::Ordering::Greater) => -1,
            _ => 0,
        },
        (false, true) => i64::from(a.value <= b.value),
        (true, false) => -i64::from(b.value <= a.value),
        (true, true) => 0,
    }
}

/// The chance that a run of `a` is sooner than one of `b`, ties and undecidable pairs
/// counted half: `(W + n1 n2) / (2 n1 n2)` with `W` the sum of the cross-pair scores
/// (what [`gehan`] reports as [`RankTest::sooner`]); `None` if either is empty.
pub fn sooner(a: &[Obs], b: &[Obs]) -> Option<f64> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let pairs = (a.len() * b.len()) as f64;
    Some((cross_score(a, b) as f64 + pairs) / (2.0 * pairs))
}

/// `W`: the sum of [`score`] over every pair of a run of `a` and a run of `b`.
fn cross_score(a: &[Obs], b: &[Obs]) -> i64 {
    a.iter()
        .map(|&x| b.iter().map(|&y| score(x, y)).sum::<i64>())
        .sum()
}

/// Which way two samples lean: the sign of `W` in [`sooner`] (`1`: `a` tends to be
/// sooner, `-1`: `b`, `0`: neither); `0` if either is empty.
pub fn lean(a: &[Obs], b: &[Obs]) -> i64 {
    cross_score(a, b).signum()
}

/// Whether the way `a` and `b` lean ([`lean`]) rests on one run: some run of either
/// sample, had it gone otherwise (replaced by one that solves at once or by one that
/// never solves), would lean them otherwise (to the other side or to neither). Those two
/// bound the score of every pair the run is in, so no other outcome reaches further.
/// One run moves `W` by at most twice the other sample's size: with 3 runs against 3, a
/// `|W|` of 5 or less can flip (7 of 9 pairs sooner when none ties), 7 or more cannot.
pub fn one_run_could_flip(a: &[Obs], b: &[Obs]) -> bool {
    let now = lean(a, b);
    let extremes = [Obs::solved(0.0), Obs::censored(f64::INFINITY)];
    let replaced = |sample: &[Obs], i: usize, by: Obs| {
        let mut v = sample.to_vec();
        v[i] = by;
        v
    };
    extremes.iter().any(|&by| {
        (0..a.len()).any(|i| lean(&replaced(a, i, by), b) != now)
            || (0..b.len()).any(|i| lean(a, &replaced(b, i, by)) != now)
    })
}

/// The order of [`ordered`] on two quantiles: values by value, then bounds by bound
/// (a bound leans on a run that never solved, which ranks after every solved one).
pub fn quantile_order(a: &Quantile, b: &Quantile) -> std::cmp::Ordering {
    let key = |q: &Quantile| match *q {
        Quantile::Value(v) => (false, v),
        Quantile::Above(v) => (true, v),
    };
    let (ka, kb) = (key(a), key(b));
    ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
}

/// Most splits of the pooled runs that the exact test enumerates.
pub const EXACT_MAX: u64 = 200_000;

/// Result of [`gehan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RankTest {
    /// Size of the first sample.
    pub n1: usize,
    /// Size of the second sample.
    pub n2: usize,
    /// Sum of the pair scores, positive when the first sample tends to be sooner.
    pub w: i64,
    /// `(W + n1 n2) / (2 n1 n2)`: the chance that a run of the first sample is sooner
    /// than one of the second, ties and undecidable pairs counted half.
    pub sooner: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// Whether `p` is exact (full enumeration) or the normal approximation.
    pub exact: bool,
}

/// Gehan's test of `a` against `b` (see the module doc); `None` if either is empty.
pub fn gehan(a: &[Obs], b: &[Obs]) -> Option<RankTest> {
    let (n1, n2) = (a.len(), b.len());
    if n1 == 0 || n2 == 0 {
        return None;
    }
    let pooled: Vec<Obs> = a.iter().chain(b).copied().collect();
    let n = pooled.len();
    // U_i = sum_j score(i, j); W = sum of U_i over the first sample.
    let u: Vec<i64> = pooled
        .iter()
        .map(|&x| pooled.iter().map(|&y| score(x, y)).sum())
        .collect();
    let w: i64 = u[..n1].iter().sum();
    let sooner = sooner(a, b)?;
    let splits = binomial(n as u64, n1 as u64);
    let (p, exact) = if splits <= EXACT_MAX {
        let mut extreme = 0u64;
        for_each_subset_sum(&u, n1, &mut |s| extreme += u64::from(s.abs() >= w.abs()));
        (extreme as f64 / splits as f64, true)
    } else {
        let sum_sq: f64 = u.iter().map(|&x| (x * x) as f64).sum();
        let var = (n1 * n2) as f64 / (n * (n - 1)) as f64 * sum_sq;
        let p = if var > 0.0 {
            libm::erfc((w as f64).abs() / var.sqrt() / std::f64::consts::SQRT_2)
        } else {
            1.0
        };
        (p, false)
    };
    Some(RankTest {
        n1,
        n2,
        w,
        sooner,
        p: p.min(1.0),
        exact,
    })
}

/// The smallest two-sided p-value the exact test can give with `n1` and `n2` runs (all of
/// one sample sooner than all of the other, no ties): `2 / C(n1 + n2, n1)`, at most 1.
pub fn smallest_p(n1: usize, n2: usize) -> f64 {
    (2.0 / binomial((n1 + n2) as u64, n1 as u64) as f64).min(1.0)
}

/// `C(n, k)`, saturating.
fn binomial(n: u64, k: u64) -> u64 {
    let k = k.min(n - k.min(n));
    (0..k).fold(1u64, |acc, i| acc.saturating_mul(n - i) / (i + 1))
}

/// Calls `f` with the sum of every `k`-subset of `values`.
fn for_each_subset_sum(values: &[i64], k: usize, f: &mut dyn FnMut(i64)) {
    fn go(values: &[i64], k: usize, sum: i64, f: &mut dyn FnMut(i64)) {
        if k == 0 {
            f(sum);
            return;
        }
        for i in 0..values.len() {
            if values.len() - i < k {
                break;
            }
            go(&values[i + 1..], k - 1, sum + values[i], f);
        }
    }
    go(values, k, 0, f);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn solved(v: &[f64]) -> Vec<Obs> {
        v.iter().map(|&x| Obs::solved(x)).collect()
    }

    /// A lean of 7 of 9 pairs can flip with one run, one of 8 cannot; a tie of
    /// unsolved runs breaks with any run that solves; a change to *neither* counts.
    #[test]
    fn one_run_could_flip_exactly_where_one_run_reaches_the_other_side() {
        let never = |n: usize| vec![Obs::censored(3000.0); n];
        // 9 of 9 pairs: PER all sooner.
        assert!(!one_run_could_flip(
            &solved(&[500.0, 510.0, 520.0]),
            &solved(&[600.0, 610.0, 620.0])
        ));
        // 8 of 9 pairs, W = 7: still not.
        let (a, b) = (
            solved(&[500.0, 510.0, 605.0]),
            solved(&[600.0, 610.0, 620.0]),
        );
        assert_eq!(sooner(&a, &b), Some(16.0 / 18.0));
        assert!(!one_run_could_flip(&a, &b));
        // 7 of 9, W = 5: the run at 500 never solving gives W = -1.
        let (a, b) = (
            solved(&[500.0, 510.0, 615.0]),
            solved(&[600.0, 610.0, 620.0]),
        );
        assert_eq!(sooner(&a, &b), Some(14.0 / 18.0));
        assert!(one_run_could_flip(&a, &b));
        assert!(one_run_could_flip(&b, &a), "symmetric");
        // Nothing solved: no lean, and one solving run makes one.
        assert_eq!(lean(&never(3), &never(3)), 0);
        assert!(one_run_could_flip(&never(3), &never(3)));
        // 3 solved against 3 unsolved: W = 9, a replaced run moves at most 3 pairs.
        assert_eq!(lean(&solved(&[500.0, 600.0, 700.0]), &never(3)), 1);
        assert!(!one_run_could_flip(
            &solved(&[500.0, 600.0, 700.0]),
            &never(3)
        ));
        // 1 solved of 3 against none: W = 3, and that run never solving makes a tie.
        let mut a = never(2);
        a.push(Obs::solved(900.0));
        assert!(one_run_could_flip(&a, &never(3)));
    }

    #[test]
    fn quantiles_are_type_7_and_censoring_makes_bounds() {
        let x = solved(&[4.0, 1.0, 3.0, 2.0]);
        assert_eq!(quantile(&x, 0.5), Some(Quantile::Value(2.5)));
        assert_eq!(quantile(&x, 0.25), Some(Quantile::Value(1.75)));
        assert_eq!(quantile(&[], 0.5), None);
        let mut y = solved(&[700.0, 900.0]);
        y.push(Obs::censored(3000.0));
        assert_eq!(quantile(&y, 0.5), Some(Quantile::Value(900.0)));
        assert_eq!(quantile(&y, 0.75), Some(Quantile::Above(1950.0)));
        // A censored run ranks after a solved one even when it stopped earlier.
        let z = vec![Obs::censored(500.0), Obs::solved(800.0)];
        assert_eq!(quantile(&z, 0.0), Some(Quantile::Value(800.0)));
    }

    #[test]
    fn without_censoring_it_is_mann_whitney() {
        // Complete separation, 3 vs 3: exact two-sided p = 2 / C(6, 3).
        let t = gehan(&solved(&[1.0, 2.0, 3.0]), &solved(&[4.0, 5.0, 6.0])).unwrap();
        assert_eq!((t.w, t.sooner, t.exact), (9, 1.0, true));
        assert!((t.p - 0.1).abs() < 1e-12);
        // W = U1 - U2 and Mantel's variance is Mann–Whitney's 4 n1 n2 (N + 1) / 12.
        let a = solved(&[3.0, 8.0, 1.0, 9.0, 12.0]);
        let b = solved(&[5.0, 2.0, 11.0, 7.0, 10.0, 4.0]);
        let t = gehan(&a, &b).unwrap();
        let u1: i64 = a
            .iter()
            .map(|x| b.iter().filter(|y| x.value < y.value).count() as i64)
            .sum();
        assert_eq!(t.w, 2 * u1 - 30);
        let pooled: Vec<Obs> = a.iter().chain(&b).copied().collect();
        let sum_sq: i64 = pooled
            .iter()
            .map(|&x| pooled.iter().map(|&y| score(x, y)).sum::<i64>().pow(2))
            .sum();
        let var = 30.0 / (11.0 * 10.0) * sum_sq as f64;
        assert!((var - 4.0 * 30.0 * 12.0 / 12.0).abs() < 1e-9);
    }

    #[test]
    fn censored_runs_tie_at_the_top_and_the_large_case_is_normal() {
        // All of b unsolved at the common limit: every cross pair favours a.
        let a = solved(&[700.0, 650.0]);
        let b = vec![Obs::censored(3000.0); 2];
        let t = gehan(&a, &b).unwrap();
        assert_eq!(t.w, 4);
        // Both unsolved everywhere: nothing to tell apart.
        let t = gehan(&b, &b).unwrap();
        assert_eq!((t.w, t.p), (0, 1.0));
        // 15 vs 15 (C(30, 15) splits) uses the normal approximation; a shift is found.
        let a: Vec<Obs> = (0..15).map(|i| Obs::solved(f64::from(i))).collect();
        let b: Vec<Obs> = (0..15).map(|i| Obs::solved(f64::from(i) + 10.0)).collect();
        let t = gehan(&a, &b).unwrap();
        assert!(!t.exact && t.p < 1e-3 && t.p > 0.0, "{t:?}");
        assert_eq!(gehan(&a, &[]), None);
    }

    #[test]
    fn sooner_is_the_tests_share_of_pairs() {
        let a = solved(&[3.0, 8.0, 1.0]);
        let mut b = solved(&[5.0, 2.0]);
        b.push(Obs::censored(10.0));
        let t = gehan(&a, &b).unwrap();
        assert_eq!(sooner(&a, &b), Some(t.sooner));
        // 1 beats 5, 2, c; 3 beats 5, c; 8 beats c: 6 of 9 pairs, none tied.
        assert_eq!(sooner(&a, &b), Some(6.0 / 9.0));
        assert_eq!(sooner(&a, &[]), None);
        use std::cmp::Ordering::*;
        let (v, above) = (Quantile::Value(900.0), Quantile::Above(500.0));
        assert_eq!(quantile_order(&v, &above), Less);
        assert_eq!(
            quantile_order(&Quantile::Value(1.0), &Quantile::Value(2.0)),
            Less
        );
    }

    #[test]
    fn exact_p_counts_subsets() {
        assert_eq!(binomial(10, 5), 252);
        assert_eq!(binomial(5, 0), 1);
        let mut n = 0;
        for_each_subset_sum(&[1, 2, 3, 4], 2, &mut |_| n += 1);
        assert_eq!(n, 6);
        // The bound is what complete separation gives.
        assert!((smallest_p(3, 3) - 0.1).abs() < 1e-12);
        assert!((smallest_p(5, 5) - 2.0 / 252.0).abs() < 1e-12);
        assert_eq!(smallest_p(1, 1), 1.0);
        let t = gehan(
            &solved(&[1.0, 2.0, 3.0, 4.0, 5.0]),
            &solved(&[6.0, 7.0, 8.0, 9.0, 10.0]),
        );
        assert!((t.unwrap().p - smallest_p(5, 5)).abs() < 1e-12);
    }
}
