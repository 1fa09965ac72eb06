//! How sure a Table II is: 95% intervals of its two rates, paired intervals of their change
//! between two runs of the same episodes, and how the spread of per-episode rates divides between
//! layouts and repeats.
//!
//! **The unit is the episode.** Interventions within an episode are not independent (a robot that
//! is stuck in a corner is taken over again and again), so intervals treat each episode's
//! interventions, takeover time and duration as one draw.
//!
//! **Intervals: a seeded percentile bootstrap of the ratio estimator.** Table II's rates are
//! ratios of sums over episodes (interventions / minutes, 1 − takeover time / time), so each
//! resample draws as many episodes as there are, with replacement, sums their interventions,
//! takeover time and duration, and takes the same ratios; the interval runs from the 2.5th to the
//! 97.5th percentile of [`RESAMPLES`] resamples (linear interpolation between order statistics).
//! Why not an exact Poisson interval for the rate: it assumes interventions arrive independently
//! at a constant rate, which clustering within an episode and episodes of different difficulty
//! both break, and it gives nothing for autonomous time; the bootstrap assumes only that episodes
//! are exchangeable within a row. The generator ([`SplitMix64`]) and its seed ([`SEED`], with
//! the row's own stream) are fixed and the arithmetic is plain IEEE f64 in a fixed order, so the
//! same episodes give the same interval, byte for byte, on any machine.
//!
//! **The total is stratified by category** when every category present has at least two
//! episodes: each resample keeps each category's count, as the suite's design does, so the mix of
//! categories adds no variance it does not have. A category with a single episode would add no
//! variance at all, so with one the total is resampled over all episodes at once.
//!
//! **Small samples.** A row with one episode gets no interval. With few episodes (under about
//! ten) the percentile bootstrap is too narrow: it cannot see values the sample did not contain
//! (two episodes give at most three distinct resampled rates). Read the intervals of a small
//! suite as a lower bound on the uncertainty.
//!
//! **Paired intervals** ([`paired_rate_intervals`]): two runs of the same episodes (same scenario,
//! seed and repeat; two stacks, or two builds) are resampled together, the same episodes for both
//! in each resample, and the interval is of the difference of the two ratios. Pairing removes
//! what the episodes have in common (a hard layout is hard for both), so a change is found with
//! far fewer episodes than two separate intervals would need.
//!
//! **Layouts and repeats** ([`variance_components`]): a one-way random-effects analysis of
//! variance of per-episode rates grouped by layout (scenario and seed), its components estimated
//! by the method of moments (the between-layout one clamped at 0).

use crate::{Category, EpisodeScore};

/// Bootstrap resamples per interval.
pub const RESAMPLES: usize = 4000;
/// The bootstrap's seed; each interval adds its own stream to it.
pub const SEED: u64 = 0x5eed_b007_57a7_0001;
/// The intervals' confidence level.
pub const LEVEL: f64 = 0.95;

/// SplitMix64 (Steele, Lea and Flood, 2014): a tiny generator that is the same on every machine,
/// here so that this crate needs no random-number crate and its streams never change with one's
/// version.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator starting at `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A uniform index below `n` (`n` > 0), by multiplying into the 128-bit range (Lemire); its
    /// bias, below n / 2⁶⁴, is far under anything a bootstrap can see.
    pub fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }
}

/// The sums Table II's two rates are ratios of.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Totals {
    /// Interventions.
    pub interventions: f64,
    /// Time under the operator's control, s.
    pub takeover_s: f64,
    /// Duration, s.
    pub duration_s: f64,
}

impl Totals {
    /// One episode's.
    pub fn of(episode: &EpisodeScore) -> Self {
        Self {
            interventions: episode.takeovers.len() as f64,
            takeover_s: episode.takeover_s(),
            duration_s: episode.duration_s,
        }
    }

    fn add(&mut self, other: &Self) {
        self.interventions += other.interventions;
        self.takeover_s += other.takeover_s;
        self.duration_s += other.duration_s;
    }

    /// Interventions per minute (0 without time, as in Table II).
    pub fn interventions_per_min(&self) -> f64 {
        let minutes = self.duration_s / 60.0;
        if minutes > 0.0 { self.interventions / minutes } else { 0.0 }
    }

    /// 100 · (1 − takeover time / duration) (100 without time, as in Table II).
    pub fn autonomous_pct(&self) -> f64 {
        if self.duration_s > 0.0 { 100.0 * (1.0 - self.takeover_s / self.duration_s) } else { 100.0 }
    }
}

/// 95% intervals, `[lower, upper]`, of Table II's two rates (or of their change).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RateIntervals {
    /// Interventions per minute.
    pub interventions_per_min: [f64; 2],
    /// Autonomous time, %.
    pub autonomous_pct: [f64; 2],
}

/// The resampling strata of episodes of these categories: one per category when each has at
/// least two episodes, else one of all (a one-episode stratum would add no variance).
fn strata(categories: &[Category]) -> Vec<Vec<usize>> {
    let mut by: Vec<Vec<usize>> = Vec::new();
    for c in Category::ALL {
        let members: Vec<usize> = (0..categories.len()).filter(|&i| categories[i] == c).collect();
        if !members.is_empty() {
            by.push(members);
        }
    }
    if by.iter().any(|s| s.len() < 2) { vec![(0..categories.len()).collect()] } else { by }
}

/// The percentile interval at `level` of `stat` over [`RESAMPLES`] stratified resamples of
/// `items`.
fn bootstrap<T>(
    items: &[T],
    strata: &[Vec<usize>],
    stream: u64,
    level: f64,
    zero: T,
    add: impl Fn(&mut T, &T),
    stat: impl Fn(&T) -> [f64; 2],
) -> [[f64; 2]; 2]
where
    T: Clone,
{
    let mut rng = SplitMix64::new(SEED ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let mut values = [Vec::with_capacity(RESAMPLES), Vec::with_capacity(RESAMPLES)];
    for _ in 0..RESAMPLES {
        let mut sum = zero.clone();
        for stratum in strata {
            for _ in 0..stratum.len() {
                add(&mut sum, &items[stratum[rng.below(stratum.len())]]);
            }
        }
        let [a, b] = stat(&sum);
        values[0].push(a);
        values[1].push(b);
    }
    let tail = (1.0 - level) / 2.0;
    values.map(|mut v| {
        v.sort_by(f64::total_cmp);
        [percentile(&v, tail), percentile(&v, 1.0 - tail)]
    })
}

/// The `q` quantile of sorted values, interpolating linearly between order statistics
/// (Hyndman and Fan's type 7, R's default).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else { return f64::NAN };
    let h = last as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(last);
    let (a, b) = (sorted[lo], sorted[hi]);
    if a == b { a } else { a + (h - lo as f64) * (b - a) }
}

/// 95% intervals of Table II's rates over `episodes` (a category's, or all for the total,
/// stratified as the module says); `stream` keeps rows' resamples apart. `None` with fewer than
/// two episodes.
pub fn rate_intervals(episodes: &[&EpisodeScore], stream: u64) -> Option<RateIntervals> {
    if episodes.len() < 2 {
        return None;
    }
    let totals: Vec<Totals> = episodes.iter().map(|e| Totals::of(e)).collect();
    let categories: Vec<Category> = episodes.iter().map(|e| e.category).collect();
    let [rate, auto] =
        bootstrap(&totals, &strata(&categories), stream, LEVEL, Totals::default(), Totals::add, |t| {
            [t.interventions_per_min(), t.autonomous_pct()]
        });
    Some(RateIntervals { interventions_per_min: rate, autonomous_pct: auto })
}

/// Paired intervals at `level` ([`LEVEL`] for 95%) of the change of Table II's rates,
/// `new − base`, over matched episodes `(base, new)`, resampled together (strata from the base's
/// categories; the same resamples at any level); `None` with fewer than two pairs.
pub fn paired_rate_intervals(
    pairs: &[(&EpisodeScore, &EpisodeScore)],
    stream: u64,
    level: f64,
) -> Option<RateIntervals> {
    if pairs.len() < 2 {
        return None;
    }
    let totals: Vec<(Totals, Totals)> = pairs.iter().map(|(b, n)| (Totals::of(b), Totals::of(n))).collect();
    let categories: Vec<Category> = pairs.iter().map(|(b, _)| b.category).collect();
    let add = |s: &mut (Totals, Totals), t: &(Totals, Totals)| {
        s.0.add(&t.0);
        s.1.add(&t.1);
    };
    let [rate, auto] =
        bootstrap(&totals, &strata(&categories), stream, level, Default::default(), add, |(b, n)| {
            [n.interventions_per_min() - b.interventions_per_min(), n.autonomous_pct() - b.autonomous_pct()]
        });
    Some(RateIntervals { interventions_per_min: rate, autonomous_pct: auto })
}

/// One episode's part of a ratio of sums over episodes, `Σ num / Σ den`: the form of the tuning
/// metrics (cluster switches / minutes, tracking error / checks, latency error / plans), whose
/// intervals are bootstrapped over episodes as Table II's rates are.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Ratio {
    /// The numerator's part.
    pub num: f64,
    /// The denominator's part.
    pub den: f64,
}

impl Ratio {
    /// The ratio of these sums (`None` without a denominator).
    pub fn value(&self) -> Option<f64> {
        (self.den > 0.0).then(|| self.num / self.den)
    }

    /// The sum of `parts`.
    pub fn sum<'a>(parts: impl IntoIterator<Item = &'a Ratio>) -> Ratio {
        let mut s = Ratio::default();
        for p in parts {
            s.add(p);
        }
        s
    }

    fn add(&mut self, other: &Self) {
        self.num += other.num;
        self.den += other.den;
    }
}

/// The 95% interval of a ratio of sums over episodes `(category, part)`, stratified by category
/// as the rates' total is; episodes without a denominator are left out. `None` with fewer than
/// two episodes left.
pub fn ratio_interval(parts: &[(Category, Ratio)], stream: u64) -> Option<[f64; 2]> {
    let kept: Vec<&(Category, Ratio)> = parts.iter().filter(|(_, r)| r.den > 0.0).collect();
    if kept.len() < 2 {
        return None;
    }
    let items: Vec<Ratio> = kept.iter().map(|(_, r)| *r).collect();
    let categories: Vec<Category> = kept.iter().map(|(c, _)| *c).collect();
    let [v, _] = bootstrap(&items, &strata(&categories), stream, LEVEL, Ratio::default(), Ratio::add, |r| {
        let v = r.value().unwrap_or(f64::NAN);
        [v, v]
    });
    Some(v)
}

/// The paired interval at `level` of the change of a ratio of sums, `new − base`, over matched
/// episodes `(category, base, new)` resampled together; pairs without a denominator on either
/// side are left out. `None` with fewer than two pairs left.
pub fn paired_ratio_interval(
    pairs: &[(Category, Ratio, Ratio)],
    stream: u64,
    level: f64,
) -> Option<[f64; 2]> {
    let kept: Vec<&(Category, Ratio, Ratio)> =
        pairs.iter().filter(|(_, b, n)| b.den > 0.0 && n.den > 0.0).collect();
    if kept.len() < 2 {
        return None;
    }
    let items: Vec<(Ratio, Ratio)> = kept.iter().map(|(_, b, n)| (*b, *n)).collect();
    let categories: Vec<Category> = kept.iter().map(|(c, _, _)| *c).collect();
    let add = |s: &mut (Ratio, Ratio), t: &(Ratio, Ratio)| {
        s.0.add(&t.0);
        s.1.add(&t.1);
    };
    let [v, _] = bootstrap(&items, &strata(&categories), stream, level, Default::default(), add, |(b, n)| {
        let v = n.value().unwrap_or(f64::NAN) - b.value().unwrap_or(f64::NAN);
        [v, v]
    });
    Some(v)
}

/// The standard normal's 97.5th percentile: a two-sided test at 5%.
pub const Z_TWO_SIDED_5: f64 = 1.959_963_984_540_054;
/// The standard normal's 80th percentile: 80% power.
pub const Z_POWER_80: f64 = 0.841_621_233_572_914_3;

/// How many episodes a suite needs to detect a change of `delta` in a rate at 80% power with a
/// two-sided test at 5%, from a 95% `interval` of it estimated over `episodes`; `None` without
/// spread to go by (an interval of zero width) or with `delta` not above 0.
///
/// The interval gives the rate's standard error, `se = width / (2 · 1.96)`, and so the
/// per-episode spread `σ = se · √n`; a test finds `delta` with 80% power when its standard error
/// is `delta / (1.96 + 0.84)`, so `n' = n · (se · 2.80 / delta)²` (the normal approximation; with
/// under about ten episodes the bootstrap interval is too narrow, and so is this count).
/// `paired`: the interval is already of a paired difference (two runs of the same episodes,
/// `egonav report compare`); otherwise it is of one run, and the difference of two independent
/// runs of `n'` episodes each has twice its variance. Pairing on the same episodes, as
/// `--baseline` does, needs fewer: the independent count is an upper bound when the two runs'
/// episodes correlate positively, as the same layouts do.
pub fn episodes_for_power(interval: [f64; 2], episodes: usize, delta: f64, paired: bool) -> Option<usize> {
    let se = (interval[1] - interval[0]) / (2.0 * Z_TWO_SIDED_5);
    if !(se > 0.0 && delta > 0.0 && se.is_finite()) {
        return None;
    }
    let variance_factor = if paired { 1.0 } else { 2.0 };
    let n = episodes as f64 * variance_factor * (se * (Z_TWO_SIDED_5 + Z_POWER_80) / delta).powi(2);
    Some((n.ceil() as usize).max(2))
}

/// The two variance components of a one-way random-effects model `y = μ + a_group + e`: the
/// variance of the group effects (between layouts) and of the residuals (between repeats of one
/// layout).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VarianceComponents {
    /// Groups (layouts).
    pub groups: usize,
    /// Observations (episodes).
    pub observations: usize,
    /// The variance between groups, σ²_a = (MS_between − MS_within) / n₀, clamped at 0.
    pub between: f64,
    /// The variance within groups, σ²_e = MS_within.
    pub within: f64,
}

impl VarianceComponents {
    /// The share of the variance that lies between groups, σ²_a / (σ²_a + σ²_e) (the intraclass
    /// correlation); 0 when there is no variance at all.
    pub fn between_share(&self) -> f64 {
        let all = self.between + self.within;
        if all > 0.0 { self.between / all } else { 0.0 }
    }
}

/// The method-of-moments variance components of `groups` (each a layout's per-episode values, one
/// per repeat; unequal sizes allowed: n₀ = (N − Σnᵢ²/N) / (k − 1)). Empty groups are skipped;
/// `None` with fewer than two groups or no group of two values.
pub fn variance_components(groups: &[Vec<f64>]) -> Option<VarianceComponents> {
    let groups: Vec<&Vec<f64>> = groups.iter().filter(|g| !g.is_empty()).collect();
    let k = groups.len();
    let n: usize = groups.iter().map(|g| g.len()).sum();
    if k < 2 || n <= k {
        return None;
    }
    let mean = |g: &[f64]| g.iter().sum::<f64>() / g.len() as f64;
    let grand = groups.iter().flat_map(|g| g.iter()).sum::<f64>() / n as f64;
    let (mut ss_between, mut ss_within) = (0.0, 0.0);
    for g in &groups {
        let m = mean(g);
        ss_between += g.len() as f64 * (m - grand).powi(2);
        ss_within += g.iter().map(|y| (y - m).powi(2)).sum::<f64>();
    }
    let ms_between = ss_between / (k - 1) as f64;
    let ms_within = ss_within / (n - k) as f64;
    let n0 = (n as f64 - groups.iter().map(|g| (g.len() * g.len()) as f64).sum::<f64>() / n as f64)
        / (k - 1) as f64;
    Some(VarianceComponents {
        groups: k,
        observations: n,
        between: ((ms_between - ms_within) / n0).max(0.0),
        within: ms_within,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::Takeover;

    fn episode(category: Category, seconds: f64, interventions: usize) -> EpisodeScore {
        let takeover = |i: usize| Takeover {
            t: i as f64,
            duration_s: 3.0,
            cause: "contact".into(),
            hit: None,
            position: None,
            stage: None,
        };
        EpisodeScore {
            category,
            duration_s: seconds,
            distance_m: 10.0,
            takeovers: (0..interventions).map(takeover).collect(),
        }
    }

    #[test]
    fn identical_episodes_give_a_zero_width_interval_at_their_rate() {
        let e = episode(Category::Static, 60.0, 2);
        let all = [&e, &e, &e, &e];
        let ci = rate_intervals(&all, 0).unwrap();
        assert_eq!(ci.interventions_per_min, [2.0, 2.0]);
        assert_eq!(ci.autonomous_pct, [90.0, 90.0]);
        // And a pair of identical runs changes by exactly nothing.
        let pairs = [(&e, &e), (&e, &e), (&e, &e)];
        let d = paired_rate_intervals(&pairs, 0, LEVEL).unwrap();
        assert_eq!(d.interventions_per_min, [0.0, 0.0]);
        assert_eq!(d.autonomous_pct, [0.0, 0.0]);
    }

    /// Two one-minute episodes with 1 and 3 interventions: a resample is {A, A} (1/min, p = ¼),
    /// {A, B} (2/min, ½) or {B, B} (3/min, ¼), so the 2.5th and 97.5th percentiles of 4000
    /// resamples are 1 and 3. With 0 interventions in 1 min and 2 in 3 min, the ratio estimator
    /// gives 0, 2/4 and 2/3: the interval is [0, 2/3], not the per-episode rates' [0, 2/3·…].
    #[test]
    fn a_tiny_sample_gives_the_interval_computed_by_hand() {
        let (a, b) = (episode(Category::Corridor, 60.0, 1), episode(Category::Corridor, 60.0, 3));
        let ci = rate_intervals(&[&a, &b], 7).unwrap();
        assert_eq!(ci.interventions_per_min, [1.0, 3.0]);
        // Takeovers of 3 s in 60 s: 95 % and 85 %.
        assert_eq!(ci.autonomous_pct, [85.0, 95.0]);
        let (a, b) = (episode(Category::Glass, 60.0, 0), episode(Category::Glass, 180.0, 2));
        let ci = rate_intervals(&[&a, &b], 7).unwrap();
        assert_eq!(ci.interventions_per_min[0], 0.0);
        assert!((ci.interventions_per_min[1] - 2.0 / 3.0).abs() < 1e-12, "{ci:?}");
        // One episode: no interval.
        assert_eq!(rate_intervals(&[&a], 0), None);
        assert_eq!(paired_rate_intervals(&[(&a, &b)], 0, LEVEL), None);
    }

    /// A paired change that is the same in every episode is that change, exactly; one that is
    /// +1 in one episode and −1 in the other spans 0.
    #[test]
    fn paired_intervals_follow_the_episodes_changes() {
        let base = [episode(Category::Static, 60.0, 1), episode(Category::Static, 60.0, 2)];
        let worse = [episode(Category::Static, 60.0, 2), episode(Category::Static, 60.0, 3)];
        let pairs: Vec<_> = base.iter().zip(&worse).collect();
        let d = paired_rate_intervals(&pairs, 1, LEVEL).unwrap();
        assert_eq!(d.interventions_per_min, [1.0, 1.0]);
        assert_eq!(d.autonomous_pct, [-5.0, -5.0]);
        let mixed = [episode(Category::Static, 60.0, 2), episode(Category::Static, 60.0, 1)];
        let pairs: Vec<_> = base.iter().zip(&mixed).collect();
        let d = paired_rate_intervals(&pairs, 1, LEVEL).unwrap();
        // Resamples: {1st, 1st} +1, {2nd, 2nd} −1, mixed 0.
        assert_eq!(d.interventions_per_min, [-1.0, 1.0]);
    }

    #[test]
    fn the_total_is_stratified_only_when_every_category_has_two_episodes() {
        use Category::{Dynamic, Glass, Static};
        assert_eq!(strata(&[Static, Glass, Static, Glass]), vec![vec![0, 2], vec![1, 3]]);
        assert_eq!(strata(&[Static, Glass, Dynamic, Dynamic]), vec![vec![0, 1, 2, 3]]);
        // Stratified: each resample keeps one static pair and one glass pair, so two categories
        // whose episodes are alike within give a zero-width total however different they are.
        let (s, g) = (episode(Static, 60.0, 0), episode(Glass, 60.0, 4));
        let ci = rate_intervals(&[&s, &g, &s, &g], 4).unwrap();
        assert_eq!(ci.interventions_per_min, [2.0, 2.0]);
    }

    #[test]
    fn resampling_is_seeded_the_same_every_time() {
        let eps: Vec<EpisodeScore> =
            (0..9).map(|i| episode(Category::Dynamic, 30.0 + i as f64, i % 4)).collect();
        let refs: Vec<&EpisodeScore> = eps.iter().collect();
        let one = rate_intervals(&refs, 3).unwrap();
        assert_eq!(one, rate_intervals(&refs, 3).unwrap());
        assert!(one.interventions_per_min[0] < one.interventions_per_min[1]);
        let mut rng = SplitMix64::new(0);
        // SplitMix64's published first output for seed 0.
        assert_eq!(rng.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert!((0..1000).all(|_| rng.below(7) < 7));
    }

    #[test]
    fn ratio_intervals_by_hand_and_paired_changes_that_are_the_same_everywhere_are_exact() {
        let r = |num: f64, den: f64| Ratio { num, den };
        let c = Category::Corridor;
        // Two episodes, 1/1 and 3/1: resampled ratios 1, 2 and 3 with probabilities 1/4, 1/2,
        // 1/4, so the 95% interval runs from 1 to 3; an episode without a denominator is left out.
        let parts = [(c, r(1.0, 1.0)), (c, r(3.0, 1.0)), (c, r(5.0, 0.0))];
        assert_eq!(ratio_interval(&parts, 0), Some([1.0, 3.0]));
        assert_eq!(Ratio::sum(parts.iter().map(|(_, p)| p)).value(), Some(4.5));
        assert_eq!(ratio_interval(&parts[..1], 0), None);
        // Every episode's ratio two higher, on equal denominators: the change is 2 in every
        // resample.
        let pairs: Vec<(Category, Ratio, Ratio)> =
            (0..6).map(|i| (c, r(f64::from(i), 2.0), r(f64::from(i) + 4.0, 2.0))).collect();
        let [lo, hi] = paired_ratio_interval(&pairs, 1, LEVEL).unwrap();
        assert!((lo - 2.0).abs() < 1e-12 && (hi - 2.0).abs() < 1e-12, "{lo} {hi}");
    }

    #[test]
    fn percentiles_interpolate_between_order_statistics() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert_eq!(percentile(&v, 0.125), 1.5);
        assert_eq!(percentile(&v, 1.0), 5.0);
        assert!(percentile(&[], 0.5).is_nan());
    }

    /// Layouts {1, 3} and {5, 7}: means 2 and 6 about 4, SS_between = 16 (1 d.f.), SS_within = 4
    /// (2 d.f.), n₀ = 2: σ²_between = (16 − 2) / 2 = 7, σ²_within = 2, a share of 7/9.
    #[test]
    fn variance_components_by_hand() {
        let v = variance_components(&[vec![1.0, 3.0], vec![5.0, 7.0]]).unwrap();
        assert_eq!((v.groups, v.observations), (2, 4));
        assert_eq!((v.between, v.within), (7.0, 2.0));
        assert!((v.between_share() - 7.0 / 9.0).abs() < 1e-12);
        // Layouts that differ less than repeats do: the between component is clamped at 0.
        let v = variance_components(&[vec![0.0, 4.0], vec![1.0, 3.0]]).unwrap();
        assert_eq!((v.between, v.within), (0.0, 5.0));
        // Repeats that agree: all of it between layouts.
        let v = variance_components(&[vec![1.0, 1.0], vec![3.0, 3.0], vec![2.0]]).unwrap();
        assert_eq!(v.within, 0.0);
        assert_eq!(v.between_share(), 1.0);
        assert_eq!(variance_components(&[vec![1.0, 2.0]]), None, "one layout");
        assert_eq!(variance_components(&[vec![1.0], vec![2.0]]), None, "no repeats");
    }

    /// By hand: an interval 2 · 1.96 · 0.1 wide over 10 episodes is a standard error of 0.1; a
    /// change of 0.1 · (1.96 + 0.84) is then found at 80% power by the same 10 episodes paired,
    /// 20 each unpaired, and four times as many for half the change.
    #[test]
    fn episodes_for_power_follow_the_normal_approximation() {
        let width = 2.0 * Z_TWO_SIDED_5 * 0.1;
        let delta = 0.1 * (Z_TWO_SIDED_5 + Z_POWER_80);
        let interval = [1.0, 1.0 + width];
        // Rounding up lands on the count or one above it (the arithmetic is not exact).
        let near = |got: Option<usize>, want: usize| got.is_some_and(|g| g == want || g == want + 1);
        assert!(near(episodes_for_power(interval, 10, delta, true), 10));
        assert!(near(episodes_for_power(interval, 10, delta, false), 20));
        assert!(near(episodes_for_power(interval, 10, delta / 2.0, true), 40));
        assert_eq!(episodes_for_power([1.0, 1.0], 10, delta, true), None, "no spread to go by");
        assert_eq!(episodes_for_power(interval, 10, 0.0, true), None);
    }
}
