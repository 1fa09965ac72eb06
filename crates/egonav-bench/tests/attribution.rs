//! Intervention attribution end to end, with the constant-velocity baseline in hand-made
//! corridors: a glass pane across the way (depth sees no glass, so the plan leads into what the
//! visual memory lacks: perception) and an opaque wall across it (the filter sees it, the robot
//! stands in front of it until the operator calls it stuck: other). Every takeover carries its
//! stage and figures, and the reports show them. The paper's controller drives (its ball query
//! does not see the pane's frame; it stands where nothing is free), so each situation has the
//! cause it was built for.

#![allow(clippy::unwrap_used)]

use egonav_bench::paths::AllowedRoots;
use egonav_bench::suite::{junit, markdown};
use egonav_bench::{BaselineFactory, EpisodeId, Scenario, Suite, run_episode, run_suite};
use egonav_score::Stage;

const CORRIDOR: &str = "name = \"t\"\ncategory = \"corridor\"\nstart = [1.0, 0.0, 0.0]\n\
    [corridor]\nshape = \"straight\"\nwidth = 2.4\nlength = 12.0\n";

/// A temp bench folder with `scenes/t.toml` (`extra` appended to a straight corridor) and
/// `run.toml`, a scenario of `seconds` with the baseline and `keyframes`.
fn bench(extra: &str, seconds: f64, keyframes: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("scenes")).unwrap();
    std::fs::write(dir.path().join("scenes/t.toml"), format!("{CORRIDOR}{extra}")).unwrap();
    std::fs::write(
        dir.path().join("run.toml"),
        format!(
            "name = \"t\"\nscene = \"scenes/t.toml\"\nduration_s = {seconds}\n\
             [stack]\npredictor = \"constant-velocity\"\nkeyframes = \"{keyframes}\"\n\
             [stack.rhc]\npaper = true\n"
        ),
    )
    .unwrap();
    dir
}

fn episode(dir: &tempfile::TempDir) -> egonav_bench::EpisodeResult {
    let path = dir.path().join("run.toml");
    let scenario = Scenario::load(&path).unwrap();
    let id = EpisodeId { index: 0, scenario: scenario.name.clone(), seed: 0, repeat: 0 };
    run_episode(&scenario, id, &BaselineFactory).unwrap().0
}

#[test]
fn walking_into_glass_is_put_down_to_perception() {
    // The paper's every-frame buffer, for which the situation was built. With keyframes by place
    // the memory held 18 points on the pane where the plan met it (more than the rule's
    // `SEEN_MAX_POINTS`, too few for the filter's density test), and the same takeover is put
    // down to prediction: nothing was free.
    let dir = bench("[[glass]]\nfrom = [5.0, -1.2]\nto = [5.0, 1.2]\n", 8.0, "every");
    let result = episode(&dir);
    let takeovers = &result.score.takeovers;
    assert!(!takeovers.is_empty(), "the baseline walks into the pane: {result:?}");
    assert_eq!(result.attributions.len(), takeovers.len(), "one attribution per takeover");
    let first = &result.attributions[0];
    assert_eq!(takeovers[0].hit.as_deref(), Some("glass"), "{takeovers:?}");
    assert_eq!(takeovers[0].stage, Some(Stage::Perception), "{first:?}");
    assert_eq!(first.stage, Stage::Perception);
    assert!(first.hit_points_in_vm.unwrap() <= egonav_bench::attribution::SEEN_MAX_POINTS, "{first:?}");
    // The filter kept candidates through the pane, and by ground truth none of them was free.
    assert!(first.free_vm > 0 && first.free_gt < first.free_vm, "{first:?}");
    assert!(first.plan_age_s.unwrap() >= 0.0 && first.clearance_gt_m.unwrap() < 0.25, "{first:?}");
    assert!(result.plans.batches > 0 && result.plans.executed > 0, "{:?}", result.plans);
    assert!(result.plans.executed_margin[0] > 0, "executed plans overlapped the pane: {:?}", result.plans);
}

#[test]
fn standing_before_a_wall_until_stuck_is_other_and_reports_show_stages() {
    let dir = bench("[[walls]]\nfrom = [4.0, -1.2]\nto = [4.0, 1.2]\n", 14.0, "by-place");
    let result = episode(&dir);
    let takeovers = &result.score.takeovers;
    assert_eq!(result.attributions.len(), takeovers.len());
    assert!(
        takeovers.iter().all(|t| t.hit.as_deref() != Some("wall")),
        "the filter keeps it off: {takeovers:?}"
    );
    assert!(
        takeovers.iter().any(|t| t.cause == "stuck" && t.stage == Some(Stage::Other)),
        "stuck before the wall: {takeovers:?}"
    );
    assert!(result.plans.none_free_vm > 0, "the filter found nothing free at the wall: {:?}", result.plans);

    // The suite's reports carry the stage table and each takeover's stage.
    std::fs::write(dir.path().join("suite.toml"), "name = \"s\"\n[[episodes]]\nscenario = \"run.toml\"\n")
        .unwrap();
    let path = dir.path().join("suite.toml");
    let suite = Suite::load_in(&path, &[], &AllowedRoots::for_file(&path)).unwrap();
    let report = run_suite(&suite, None, 1, &BaselineFactory, &|_, _| {}).unwrap().0;
    let md = markdown(&report, None, &[]);
    assert!(md.contains("## Interventions by cause"), "{md}");
    assert!(md.contains("| other | "), "{md}");
    assert!(md.contains("## Plans by ground truth"), "{md}");
    assert!(junit(&report, None).contains("stuck"), "junit names the cause");
    assert!(junit(&report, None).contains("(other)"), "junit names the stage");
    // The report reads back with the attributions.
    let json = report.to_json();
    let back: egonav_bench::SuiteReport = serde_json::from_str(&json).unwrap();
    assert_eq!(back.episodes[0].attributions, report.episodes[0].attributions);
}
