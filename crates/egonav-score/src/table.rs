//! Episodes, their takeovers, and the table that sums them.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// The paper's field-trial categories: Table II's columns. A bench scene's own kind
/// (`egonav_sim::scene::Category`, which adds terrain) is mapped onto these by the bench.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Rooms with furniture (kitchen, lab, office).
    Static,
    /// Corridors and junctions.
    Corridor,
    /// Glass walls, partitions and doors.
    Glass,
    /// Pedestrians, carts and doors that move.
    Dynamic,
}

impl Category {
    /// All, in the paper's column order.
    pub const ALL: [Self; 4] = [Self::Static, Self::Corridor, Self::Glass, Self::Dynamic];

    /// The snake_case name used in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Static => "static",
            Self::Corridor => "corridor",
            Self::Glass => "glass",
            Self::Dynamic => "dynamic",
        }
    }

    /// The name as a column heading.
    pub fn title(self) -> &'static str {
        match self {
            Self::Static => "Static",
            Self::Corridor => "Corridor",
            Self::Glass => "Glass",
            Self::Dynamic => "Dynamic",
        }
    }

    /// Parses a name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }
}

/// The stage of the navigation pipeline an intervention is put down to. The bench decides it from
/// the ground truth it knows (`egonav_bench::attribution`); a field-trial log may carry one a
/// person assigned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// What was hit was missing from the visual memory at the last prediction, or misplaced there
    /// (glass, outside the buffer's field of view, stale keyframes).
    Perception,
    /// No candidate of the last batch was free by the world's ground-truth geometry.
    Prediction,
    /// Free candidates existed, but the executed one collides by ground truth.
    Selection,
    /// The executed plan was free, but the robot's actual path left it and met the obstacle.
    Tracking,
    /// A moving person, door or cart entered a path that was free when planned.
    Dynamic,
    /// Anything else: stuck, left the allowed area, stairs.
    Other,
}

impl Stage {
    /// All, in pipeline order.
    pub const ALL: [Self; 6] =
        [Self::Perception, Self::Prediction, Self::Selection, Self::Tracking, Self::Dynamic, Self::Other];

    /// The snake_case name used in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Perception => "perception",
            Self::Prediction => "prediction",
            Self::Selection => "selection",
            Self::Tracking => "tracking",
            Self::Dynamic => "dynamic",
            Self::Other => "other",
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One takeover by the safety operator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Takeover {
    /// Start, s.
    pub t: f64,
    /// How long the operator held the robot, s (3.0 by default on the bench).
    pub duration_s: f64,
    /// Why: `contact`, `imminent_contact`, `stuck`, `left_area`, `stairs_down`, `manual`, …
    pub cause: String,
    /// What was hit or nearly hit, if anything (`wall`, `glass`, `door`, `person`, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hit: Option<String>,
    /// Where the robot was, world x and y, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 2]>,
    /// The pipeline stage it is put down to, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stage: Option<Stage>,
}

/// The score of one episode (a bench run or a field trial).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeScore {
    /// Its category.
    pub category: Category,
    /// Duration, s.
    pub duration_s: f64,
    /// Distance walked, m.
    pub distance_m: f64,
    /// The takeovers.
    pub takeovers: Vec<Takeover>,
}

impl EpisodeScore {
    /// Time under the operator's control, s (takeovers clipped to the episode's end are counted
    /// as logged).
    pub fn takeover_s(&self) -> f64 {
        self.takeovers.iter().map(|t| t.duration_s).sum()
    }
}

/// One column of Table II (a category, or the total).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// `static`, `corridor`, `glass`, `dynamic` or `total`.
    pub name: String,
    /// Episodes summed.
    pub episodes: usize,
    /// Duration, min.
    pub duration_min: f64,
    /// Distance, m.
    pub distance_m: f64,
    /// Interventions.
    pub interventions: usize,
    /// Interventions per minute.
    pub interventions_per_min: f64,
    /// 100 · (1 − takeover time / duration).
    pub autonomous_pct: f64,
    /// The 95% interval of `interventions_per_min`, `[lower, upper]` (a bootstrap over the row's
    /// episodes: [`crate::stats`]); absent with fewer than two episodes, and in reports written
    /// before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interventions_per_min_ci: Option<[f64; 2]>,
    /// The 95% interval of `autonomous_pct`, as `interventions_per_min_ci`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub autonomous_pct_ci: Option<[f64; 2]>,
}

impl Row {
    /// The row of `episodes`; `stream` is its bootstrap's (rows of one table draw apart).
    fn of(name: &str, episodes: &[&EpisodeScore], stream: u64) -> Self {
        let (mut n, mut duration_s, mut distance_m, mut interventions, mut takeover_s) =
            (0, 0.0, 0.0, 0, 0.0);
        for e in episodes {
            n += 1;
            duration_s += e.duration_s;
            distance_m += e.distance_m;
            interventions += e.takeovers.len();
            takeover_s += e.takeover_s();
        }
        let duration_min = duration_s / 60.0;
        let intervals = crate::stats::rate_intervals(episodes, stream);
        Self {
            name: name.into(),
            episodes: n,
            duration_min,
            distance_m,
            interventions,
            interventions_per_min: if duration_min > 0.0 { interventions as f64 / duration_min } else { 0.0 },
            autonomous_pct: if duration_s > 0.0 { 100.0 * (1.0 - takeover_s / duration_s) } else { 100.0 },
            interventions_per_min_ci: intervals.map(|i| i.interventions_per_min),
            autonomous_pct_ci: intervals.map(|i| i.autonomous_pct),
        }
    }
}

/// The bootstrap stream of the total row (the categories' are their place in [`Category::ALL`]).
pub const TOTAL_STREAM: u64 = Category::ALL.len() as u64;

/// The bootstrap stream of a row by name: its category's place in [`Category::ALL`], or
/// [`TOTAL_STREAM`].
pub fn row_stream(name: &str) -> u64 {
    Category::ALL.iter().position(|c| c.name() == name).map_or(TOTAL_STREAM, |i| i as u64)
}

/// Table II: one row per category present, then the total.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableII {
    /// Category rows in the paper's order (only categories with episodes), then `total`.
    pub rows: Vec<Row>,
}

impl TableII {
    /// Sums episodes per category and in total, with the rates' 95% intervals.
    pub fn from_episodes(episodes: &[EpisodeScore]) -> Self {
        let all: Vec<&EpisodeScore> = episodes.iter().collect();
        Self::from_scores(&all)
    }

    /// [`TableII::from_episodes`] of borrowed scores.
    pub fn from_scores(episodes: &[&EpisodeScore]) -> Self {
        let mut rows: Vec<Row> = Category::ALL
            .iter()
            .zip(0..)
            .filter_map(|(c, stream)| {
                let of: Vec<&EpisodeScore> = episodes.iter().copied().filter(|e| e.category == *c).collect();
                (!of.is_empty()).then(|| Row::of(c.name(), &of, stream))
            })
            .collect();
        rows.push(Row::of("total", episodes, TOTAL_STREAM));
        Self { rows }
    }

    /// The row of a category (or `total`).
    pub fn row(&self, name: &str) -> Option<&Row> {
        self.rows.iter().find(|r| r.name == name)
    }

    /// The table in the paper's layout (metrics as rows, categories as columns), Markdown, to the
    /// paper's printed precision; below each rate, its 95% interval where a row has one (`—`
    /// for a row of one episode).
    pub fn to_markdown(&self) -> String {
        let mut out = String::new();
        let cols: Vec<&Row> = self.rows.iter().collect();
        let header: Vec<String> = cols.iter().map(|r| capitalise(&r.name)).collect();
        writeln!(out, "| | {} |", header.join(" | ")).ok();
        writeln!(out, "|---|{}", "---|".repeat(cols.len())).ok();
        let line = |label: &str, f: &dyn Fn(&Row) -> String| {
            format!("| {label} | {} |\n", cols.iter().map(|r| f(r)).collect::<Vec<_>>().join(" | "))
        };
        out += &line("Duration (min)", &|r| trim(r.duration_min, 1));
        out += &line("Distance (m)", &|r| format!("{:.0}", r.distance_m));
        out += &line("Interventions", &|r| r.interventions.to_string());
        out += &line("Interventions/min", &|r| format!("{:.2}", r.interventions_per_min));
        let ci = |v: Option<[f64; 2]>, d: usize| {
            v.map_or("—".to_string(), |[a, b]| format!("[{a:.d$}, {b:.d$}]"))
        };
        if cols.iter().any(|r| r.interventions_per_min_ci.is_some()) {
            out += &line("Interventions/min, 95% CI", &|r| ci(r.interventions_per_min_ci, 2));
        }
        out += &line("Autonomous time %", &|r| format!("{:.1}", r.autonomous_pct));
        if cols.iter().any(|r| r.autonomous_pct_ci.is_some()) {
            out += &line("Autonomous time %, 95% CI", &|r| ci(r.autonomous_pct_ci, 1));
        }
        out
    }
}

/// Interventions by stage (rows) and category (columns, then the total), Markdown; `unknown`
/// counts takeovers without a stage. Only the stages that occur are listed.
pub fn stage_table(episodes: &[&EpisodeScore]) -> String {
    let categories: Vec<Category> =
        Category::ALL.into_iter().filter(|c| episodes.iter().any(|e| e.category == *c)).collect();
    let count = |stage: Option<Stage>, category: Option<Category>| {
        episodes
            .iter()
            .filter(|e| category.is_none_or(|c| e.category == c))
            .flat_map(|e| &e.takeovers)
            .filter(|t| t.stage == stage)
            .count()
    };
    let mut out = String::new();
    let header: Vec<&str> = categories.iter().map(|c| c.title()).collect();
    writeln!(out, "| Stage | {} | Total |", header.join(" | ")).ok();
    writeln!(out, "|---|{}---|", "---|".repeat(categories.len())).ok();
    let stages = Stage::ALL.into_iter().map(Some).chain([None]);
    for stage in stages.filter(|s| count(*s, None) > 0) {
        let cells: Vec<String> = categories.iter().map(|c| count(stage, Some(*c)).to_string()).collect();
        let name = stage.map_or("unknown", Stage::name);
        writeln!(out, "| {name} | {} | {} |", cells.join(" | "), count(stage, None)).ok();
    }
    let totals: Vec<String> = categories
        .iter()
        .map(|c| {
            episodes.iter().filter(|e| e.category == *c).map(|e| e.takeovers.len()).sum::<usize>().to_string()
        })
        .collect();
    let all: usize = episodes.iter().map(|e| e.takeovers.len()).sum();
    writeln!(out, "| all | {} | {all} |", totals.join(" | ")).ok();
    out
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next().map(|f| f.to_uppercase().collect::<String>() + c.as_str()).unwrap_or_default()
}

/// `digits` decimals, without trailing zeros (16 → "16", 7.5 → "7.5").
fn trim(v: f64, digits: usize) -> String {
    let s = format!("{v:.digits$}");
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn takeovers(n: usize) -> Vec<Takeover> {
        (0..n)
            .map(|i| Takeover {
                t: 10.0 * i as f64,
                duration_s: 3.0,
                cause: "contact".into(),
                hit: None,
                position: None,
                stage: None,
            })
            .collect()
    }

    fn episode(category: Category, minutes: f64, metres: f64, n: usize) -> EpisodeScore {
        EpisodeScore { category, duration_s: minutes * 60.0, distance_m: metres, takeovers: takeovers(n) }
    }

    /// The paper's Table II, from its raw counts with 3.0 s takeovers, to the printed precision.
    #[test]
    fn reproduces_the_papers_table_ii() {
        let with = TableII::from_episodes(&[
            episode(Category::Static, 16.0, 471.0, 9),
            episode(Category::Corridor, 7.5, 240.0, 1),
            episode(Category::Glass, 6.5, 225.0, 5),
            episode(Category::Dynamic, 7.5, 201.0, 6),
        ]);
        let md = with.to_markdown();
        assert!(md.contains("| Duration (min) | 16 | 7.5 | 6.5 | 7.5 | 37.5 |"), "{md}");
        assert!(md.contains("| Distance (m) | 471 | 240 | 225 | 201 | 1137 |"), "{md}");
        assert!(md.contains("| Interventions | 9 | 1 | 5 | 6 | 21 |"), "{md}");
        assert!(md.contains("| Interventions/min | 0.56 | 0.13 | 0.77 | 0.80 | 0.56 |"), "{md}");
        assert!(md.contains("| Autonomous time % | 97.2 | 99.3 | 96.2 | 96.0 | 97.2 |"), "{md}");
        // One trial per category: intervals for the total only, the rows above unchanged.
        assert!(md.contains("| Interventions/min, 95% CI | — | — | — | — | ["), "{md}");
        let total = with.row("total").unwrap();
        let [lo, hi] = total.interventions_per_min_ci.unwrap();
        assert!(lo < total.interventions_per_min && total.interventions_per_min < hi, "{lo} {hi}");
        // Glass without DINOv3: 5 min, 120 m, 11 interventions → 2.2/min, 89.0 %.
        let without = TableII::from_episodes(&[episode(Category::Glass, 5.0, 120.0, 11)]);
        let glass = without.row("glass").unwrap();
        assert_eq!(format!("{:.1} {:.1}", glass.interventions_per_min, glass.autonomous_pct), "2.2 89.0");
    }

    /// Counts by stage and category, hand-made: the rows that occur, `unknown` for unstaged
    /// takeovers, and the totals.
    #[test]
    fn stage_table_counts_by_stage_and_category() {
        let mut glass = episode(Category::Glass, 1.0, 10.0, 3);
        glass.takeovers[0].stage = Some(Stage::Perception);
        glass.takeovers[1].stage = Some(Stage::Perception);
        let mut room = episode(Category::Static, 1.0, 10.0, 2);
        room.takeovers[0].stage = Some(Stage::Selection);
        room.takeovers[1].stage = Some(Stage::Perception);
        let md = stage_table(&[&room, &glass]);
        assert!(md.starts_with("| Stage | Static | Glass | Total |\n"), "{md}");
        assert!(md.contains("| perception | 1 | 2 | 3 |"), "{md}");
        assert!(md.contains("| selection | 1 | 0 | 1 |"), "{md}");
        assert!(md.contains("| unknown | 0 | 1 | 1 |"), "{md}");
        assert!(md.contains("| all | 2 | 3 | 5 |"), "{md}");
        assert!(!md.contains("tracking"), "{md}");
    }

    #[test]
    fn empty_and_partial_tables() {
        let t = TableII::from_episodes(&[]);
        assert_eq!(t.rows.len(), 1);
        assert_eq!(t.rows[0].autonomous_pct, 100.0);
        assert_eq!(Category::from_name("glass"), Some(Category::Glass));
        assert_eq!(Category::from_name("Glass"), None);
    }
}
