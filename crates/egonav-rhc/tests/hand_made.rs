//! The controller on hand-made candidate sets.

// Test helpers outside #[test] functions unwrap too: a failure is a test failure.
#![allow(clippy::unwrap_used)]

use egonav_core::math::{Isometry3, Translation3, UnitQuaternion, Vector3};
use egonav_core::{ClassSet, SemanticClass, Trajectory};
use egonav_rhc::{PredictionBatch, RecedingHorizonController, RhcParams, StopReason};
use egonav_vm::{CollisionQuery, ObstacleIndex, VmPointCloud};

/// A 5 s future at `speed` along an arc of curvature `kappa` (1/m, positive turns left), with a
/// lateral offset `offset` growing over the horizon (to spread candidates of one mode).
fn arc(kappa: f32, speed: f32, offset: f32) -> Trajectory {
    let mut poses = Vec::new();
    let (mut x, mut y, mut yaw) = (0.0f32, 0.0f32, 0.0f32);
    for i in 0..100 {
        let ds = speed * 0.05;
        yaw += kappa * ds;
        x += ds * yaw.cos();
        y += ds * yaw.sin();
        let lateral = offset * (i + 1) as f32 / 100.0;
        poses.push(Isometry3::from_parts(
            Translation3::new(x - lateral * yaw.sin(), y + lateral * yaw.cos(), 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        ));
    }
    Trajectory::from_poses(&poses)
}

fn empty_index() -> ObstacleIndex {
    ObstacleIndex::new(&VmPointCloud::default(), ClassSet::OBSTACLES, CollisionQuery::default()).unwrap()
}

/// A dense wall across the path at x = `at`, |y| < 0.6, from z = −1 to 1 (the rig's height band).
fn wall_ahead(at: f32) -> ObstacleIndex {
    let mut cloud = VmPointCloud::default();
    for i in -60..=60 {
        for j in -50..=50 {
            cloud.points.push([at, i as f32 * 0.01, j as f32 * 0.02]);
            cloud.classes.push(SemanticClass::Wall.index());
        }
    }
    ObstacleIndex::new(&cloud, ClassSet::OBSTACLES, CollisionQuery::default()).unwrap()
}

fn at(x: f32, y: f32, yaw: f32) -> Isometry3 {
    Isometry3::from_parts(
        Translation3::new(x, y, 1.3),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

#[test]
fn candidates_through_a_wall_are_dropped() {
    let mut candidates: Vec<Trajectory> = (0..20).map(|k| arc(0.0, 1.0, 0.02 * k as f32 - 0.2)).collect();
    candidates.extend((0..10).map(|k| arc(0.6, 1.0, 0.02 * k as f32)));
    let mut rhc = RecedingHorizonController::new(RhcParams::default()).unwrap();
    let batch =
        PredictionBatch { observed_at: 0.0, world_from_ego: at(0.0, 0.0, 0.0), candidates: &candidates };
    let sel = rhc.on_prediction(&batch, &wall_ahead(2.0), 0.5).unwrap();
    assert_eq!(sel.kept, (20..30).collect::<Vec<_>>(), "only the left turns pass the wall");
    assert!(sel.chosen_candidate >= 20);
}

/// A wall 4 m ahead, hit within 16 cm from 3.84 m on: walking at 1 m/s a future reaches it after
/// 3.8 s, at 1.4 m/s after 2.7 s. The default horizon (60 steps, 3 s) keeps the slow futures and
/// drops the fast; the paper's whole 5 s drops both, and the robot would stand.
#[test]
fn the_collision_horizon_is_the_first_3_s_of_each_future() {
    let mut candidates: Vec<Trajectory> = (0..10).map(|k| arc(0.0, 1.0, 0.02 * k as f32 - 0.1)).collect();
    candidates.extend((0..10).map(|k| arc(0.0, 1.4, 0.02 * k as f32 - 0.1)));
    let batch =
        PredictionBatch { observed_at: 0.0, world_from_ego: at(0.0, 0.0, 0.0), candidates: &candidates };
    let wall = wall_ahead(4.0);
    assert_eq!(RhcParams::default().collision_steps, 60);
    let mut three_s = RecedingHorizonController::new(RhcParams::default()).unwrap();
    let sel = three_s.on_prediction(&batch, &wall, 0.5).unwrap();
    assert_eq!(sel.kept, (0..10).collect::<Vec<_>>(), "the 1 m/s futures are free for 3 s");
    assert_eq!(RhcParams::paper().collision_steps, 100, "the paper's filter checks the whole 5 s");
    let mut five_s =
        RecedingHorizonController::new(RhcParams { collision_steps: 100, ..RhcParams::default() }).unwrap();
    let err = five_s.on_prediction(&batch, &wall, 0.5).unwrap_err();
    assert!(matches!(err, StopReason::NoCollisionFreeCandidate { candidates: 20, .. }), "{err:?}");
}

/// A robot 0.1 m from a wall, within the query's 0.16 m: every future starts inside the radius.
/// The paper's filter drops them all, whichever way they go, so the robot would stand there for
/// good; with the escape the futures that back away (never nearer than the robot is) are kept,
/// and those into the wall are still dropped.
#[test]
fn a_robot_within_the_radius_of_a_wall_may_back_away_from_it() {
    let mut candidates: Vec<Trajectory> = (0..10).map(|k| arc(0.0, 1.0, 0.02 * k as f32 - 0.1)).collect();
    candidates.extend((0..10).map(|k| arc(0.0, -0.5, 0.02 * k as f32 - 0.1)));
    let batch =
        PredictionBatch { observed_at: 0.0, world_from_ego: at(0.0, 0.0, 0.0), candidates: &candidates };
    let wall = wall_ahead(0.1);
    let mut escaping = RecedingHorizonController::new(RhcParams::default()).unwrap();
    let sel = escaping.on_prediction(&batch, &wall, 0.5).unwrap();
    assert_eq!(sel.kept, (10..20).collect::<Vec<_>>(), "only the futures backing away");
    let mut params = RhcParams::default();
    params.recovery.escape = false;
    let mut pinned = RecedingHorizonController::new(params).unwrap();
    let err = pinned.on_prediction(&batch, &wall, 0.5).unwrap_err();
    assert!(matches!(err, StopReason::NoCollisionFreeCandidate { candidates: 20, .. }), "{err:?}");
    assert!(!RhcParams::paper().recovery.escape, "the paper's filter has no escape");
}

#[test]
fn three_modes_become_three_clusters_and_the_largest_wins() {
    let mut candidates = Vec::new();
    for (kappa, n) in [(0.0, 30), (0.5, 20), (-0.5, 14)] {
        candidates.extend((0..n).map(|k| arc(kappa, 1.0, 0.01 * k as f32 - 0.1)));
    }
    let mut rhc = RecedingHorizonController::new(RhcParams::default()).unwrap();
    let batch =
        PredictionBatch { observed_at: 0.0, world_from_ego: at(0.0, 0.0, 0.0), candidates: &candidates };
    let sel = rhc.on_prediction(&batch, &empty_index(), 0.5).unwrap();
    let mut sizes: Vec<usize> = sel.scores.iter().map(|s| s.size).collect();
    sizes.sort_unstable();
    assert_eq!(sizes, [14, 20, 30]);
    let chosen = &sel.scores[sel.chosen_cluster];
    assert_eq!(chosen.size, 30);
    assert!((chosen.popularity - 30.0 / 64.0).abs() < 1e-6);
    assert!(sel.chosen_candidate < 30, "the straight mode's medoid");
    // The medoid of a fan of 30 offsets is its median member (the lower of the middle two).
    assert_eq!(sel.chosen_candidate, 14);
}

/// A T-junction: nearly half the candidates turn left, nearly half right, which half is larger
/// alternating, and a few slow down (a third mode, as k = 3 expects).
fn t_junction(cycle: usize) -> Vec<Trajectory> {
    let (left, right) = if cycle.is_multiple_of(2) { (29, 31) } else { (31, 29) };
    let mut c: Vec<Trajectory> = (0..left).map(|k| arc(0.8, 1.0, 0.005 * k as f32)).collect();
    c.extend((0..right).map(|k| arc(-0.8, 1.0, -0.005 * k as f32)));
    c.extend((0..4).map(|k| arc(0.0, 0.3, 0.01 * k as f32)));
    c
}

/// The side chosen at each cycle, and the cycles the controller counted as a cluster switch.
fn modes_chosen(momentum_weight: f32) -> (Vec<bool>, Vec<bool>) {
    let params = RhcParams { momentum_weight, ..Default::default() };
    let mut rhc = RecedingHorizonController::new(params).unwrap();
    let mut chose_left = Vec::new();
    let mut switched = Vec::new();
    for cycle in 0..6 {
        // The robot creeps forward 0.2 m per cycle while deciding.
        let t = cycle as f64 * 0.5;
        let candidates = t_junction(cycle);
        let batch = PredictionBatch {
            observed_at: t,
            world_from_ego: at(0.2 * cycle as f32, 0.0, 0.0),
            candidates: &candidates,
        };
        let sel = rhc.on_prediction(&batch, &empty_index(), t + 0.4).unwrap();
        chose_left.push(sel.scores[sel.chosen_cluster].centre[1] > 0.0);
        switched.push(sel.is_cluster_switch());
    }
    (chose_left, switched)
}

#[test]
fn the_momentum_term_keeps_the_chosen_mode_at_a_t_junction() {
    let (without, switched) = modes_chosen(0.0);
    assert_eq!(without, [false, true, false, true, false, true], "popularity alone flips every cycle");
    // The first selection has no intention to switch from; every flip after it is a switch.
    assert_eq!(switched, [false, true, true, true, true, true]);
    let (with, switched) = modes_chosen(RhcParams::default().momentum_weight);
    assert!(with.iter().all(|l| *l == with[0]), "momentum commits to one side: {with:?}");
    assert!(switched.iter().all(|s| !s), "keeping to one side is no switch: {switched:?}");
}

#[test]
fn latency_compensation_drops_the_segment_already_past() {
    let candidates = vec![arc(0.0, 1.0, 0.0); 8];
    let batch =
        PredictionBatch { observed_at: 10.0, world_from_ego: at(0.0, 0.0, 0.0), candidates: &candidates };
    let mut rhc = RecedingHorizonController::new(RhcParams::default()).unwrap();
    let sel = rhc.on_prediction(&batch, &empty_index(), 10.5).unwrap();
    assert_eq!((sel.latency_s, sel.discarded_steps), (0.5, 10), "0.5 s at 20 Hz");
    let plan = rhc.plan().unwrap();
    assert_eq!(plan.points.len(), 90);
    // The first kept waypoint is the one predicted for t = 10.55: 0.55 m ahead.
    assert!((plan.points[0].t - 10.55).abs() < 1e-9 && (plan.points[0].x - 0.55).abs() < 1e-5);

    // The estimate is an average: a second batch 0.3 s late discards by the smoothed estimate.
    let batch = PredictionBatch { observed_at: 11.0, ..batch };
    let sel = rhc.on_prediction(&batch, &empty_index(), 11.3).unwrap();
    let expected = 0.3 * 0.3 + 0.7 * 0.5;
    assert!((sel.latency_s - expected).abs() < 1e-12);
    assert_eq!(sel.discarded_steps, (expected / 0.05).floor() as usize);

    // Without compensation the plan starts at the present and nothing is discarded.
    let mut params = RhcParams::default();
    params.latency.compensate = false;
    let mut rhc = RecedingHorizonController::new(params).unwrap();
    let sel =
        rhc.on_prediction(&PredictionBatch { observed_at: 10.0, ..batch }, &empty_index(), 10.5).unwrap();
    assert_eq!(sel.discarded_steps, 0);
    assert!((rhc.plan().unwrap().points[0].t - 10.55).abs() < 1e-9 && rhc.plan().unwrap().points[0].x < 0.06);
}

#[test]
fn bad_batches_stop_the_robot_and_a_good_one_resumes() {
    let good = vec![arc(0.0, 1.0, 0.0); 4];
    let mut rhc = RecedingHorizonController::new(RhcParams::default()).unwrap();
    let robot = at(0.0, 0.0, 0.0);
    assert_eq!(rhc.command(0.0, &robot), Err(StopReason::NoPlan));
    rhc.on_prediction(
        &PredictionBatch { observed_at: 0.0, world_from_ego: robot, candidates: &good },
        &empty_index(),
        0.2,
    )
    .unwrap();
    let cmd = rhc.command(0.2, &robot).unwrap();
    assert!(cmd.vx > 0.5 && cmd.vy.abs() < 1e-4 && cmd.wz.abs() < 1e-4, "{cmd:?}");

    let mut nan = good.clone();
    let mut tensor = nan[2].clone().into_tensor();
    tensor[50] = f32::NAN;
    nan[2] = Trajectory::from_tensor(tensor).unwrap();
    let e = rhc.on_prediction(
        &PredictionBatch { observed_at: 0.5, world_from_ego: robot, candidates: &nan },
        &empty_index(),
        0.7,
    );
    assert_eq!(e, Err(StopReason::NonFinitePrediction { candidate: 2 }));
    assert_eq!(rhc.command(0.7, &robot), Err(StopReason::NoPlan), "the plan is dropped");

    let e = rhc.on_prediction(
        &PredictionBatch { observed_at: 1.0, world_from_ego: robot, candidates: &good },
        &wall_ahead(1.0),
        1.2,
    );
    assert!(matches!(e, Err(StopReason::NoCollisionFreeCandidate { candidates: 4, .. })), "{e:?}");
    assert_eq!(
        rhc.on_prediction(
            &PredictionBatch { observed_at: 1.0, world_from_ego: robot, candidates: &[] },
            &empty_index(),
            1.2
        ),
        Err(StopReason::EmptyBatch)
    );

    rhc.on_prediction(
        &PredictionBatch { observed_at: 1.5, world_from_ego: robot, candidates: &good },
        &empty_index(),
        1.7,
    )
    .unwrap();
    assert!(rhc.command(1.7, &robot).is_ok(), "recovers by itself");
    // Until the plan runs out.
    assert!(matches!(rhc.command(6.6, &robot), Err(StopReason::PlanExhausted { .. })));
}

#[test]
fn a_new_plan_blends_in_over_the_old_one() {
    let straight = vec![arc(0.0, 1.0, 0.0); 4];
    let left = vec![arc(0.0, 1.0, 1.0); 4]; // drifts 1 m left over 5 s
    let robot = at(0.0, 0.0, 0.0);
    let mut rhc = RecedingHorizonController::new(RhcParams::default()).unwrap();
    rhc.on_prediction(
        &PredictionBatch { observed_at: 0.0, world_from_ego: robot, candidates: &straight },
        &empty_index(),
        0.0,
    )
    .unwrap();
    rhc.on_prediction(
        &PredictionBatch { observed_at: 1.0, world_from_ego: robot, candidates: &left },
        &empty_index(),
        1.0,
    )
    .unwrap();
    // At the switch the reference is still the old plan; after blend_s (0.5 s) it is the new one.
    let start = rhc.reference(1.05).unwrap(); // the new plan's first waypoint, 10% blended in
    assert!(start.y.abs() < 0.002, "{start:?}");
    let half = rhc.reference(1.25).unwrap();
    let new_at_half = 0.25 / 5.0;
    assert!((half.y - 0.5 * new_at_half).abs() < 0.01, "{half:?}");
    let done = rhc.reference(1.6).unwrap();
    assert!((done.y - 0.6 / 5.0).abs() < 0.01, "{done:?}");
}

/// A dense wall along x = `x0`..`x1` at y = `y`, from z = −1 to 1.
fn wall_along(cloud: &mut VmPointCloud, x0: f32, x1: f32, y: f32) {
    let n = ((x1 - x0) / 0.01) as i32;
    for i in 0..=n {
        for j in -50..=50 {
            cloud.points.push([x0 + i as f32 * 0.01, y, j as f32 * 0.02]);
            cloud.classes.push(SemanticClass::Wall.index());
        }
    }
}

/// Walled in ahead and on the left, open on the right: with the turning recovery, a batch with
/// nothing free turns the robot right in place until it faces the open side, then it stands; a
/// good batch or a reset ends the turn. Without it, the robot stands at once.
#[test]
fn with_nothing_free_the_recovery_turns_toward_open_space() {
    let mut cloud = VmPointCloud::default();
    wall_along(&mut cloud, -0.3, 0.7, 0.7); // left
    for i in -60..=60 {
        for j in -50..=50 {
            cloud.points.push([0.7, i as f32 * 0.01, j as f32 * 0.02]); // ahead, |y| < 0.6
            cloud.classes.push(SemanticClass::Wall.index());
        }
    }
    wall_along(&mut cloud, -1.0, -0.3, 0.7); // behind on the left
    let index = ObstacleIndex::new(&cloud, ClassSet::OBSTACLES, CollisionQuery::default()).unwrap();
    let mut params = RhcParams::default();
    params.recovery.turn = true;
    let bearing = egonav_rhc::open_bearing(&index, &params);
    assert!(bearing < -1.0, "the open side is to the right: {bearing}");

    let ahead: Vec<Trajectory> = (0..8).map(|k| arc(0.0, 1.0, 0.02 * k as f32)).collect();
    let robot = at(0.0, 0.0, 0.0);
    let mut rhc = RecedingHorizonController::new(params).unwrap();
    let batch = PredictionBatch { observed_at: 0.0, world_from_ego: robot, candidates: &ahead };
    let e = rhc.on_prediction(&batch, &index, 0.5);
    assert!(
        matches!(e, Err(StopReason::NoCollisionFreeCandidate { open_bearing: Some(b), .. }) if (b - bearing).abs() < 1e-6),
        "{e:?}"
    );
    let turn = rhc.command(0.55, &robot).unwrap();
    assert!(turn.wz < 0.0 && turn.vx == 0.0 && turn.vy == 0.0, "turns right in place: {turn:?}");
    // Facing the open bearing, the turn is done: it stands.
    assert_eq!(rhc.command(2.0, &at(0.0, 0.0, bearing)), Err(StopReason::NoPlan));
    rhc.reset();
    assert_eq!(rhc.command(2.0, &robot), Err(StopReason::NoPlan), "a reset ends it");

    let mut standing = RecedingHorizonController::new(RhcParams::paper()).unwrap();
    let e = standing.on_prediction(&batch, &index, 0.5);
    assert_eq!(e, Err(StopReason::NoCollisionFreeCandidate { candidates: 8, open_bearing: None }));
    assert_eq!(standing.command(0.55, &robot), Err(StopReason::NoPlan), "the paper's stack stands");
}
