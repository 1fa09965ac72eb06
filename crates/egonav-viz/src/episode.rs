//! The rerun recording of a bench episode or a training walk: the world, the robot, the camera;
//! in an episode (as an [`EpisodeObserver`]) also the visual memory, the predicted futures, the
//! commands and the operator's interventions; all on the sim-time timeline.

use std::path::{Path, PathBuf};

use egonav_bench::{EpisodeId, EpisodeObserver, EpisodeResult, ObserverFactory, Scenario};
use egonav_core::RgbdFrame;
use egonav_core::math::{Isometry3, Real, yaw_rotation};
use egonav_score::Takeover;
use egonav_sim::geometry::{ShapeKind, Solid};
use egonav_sim::world::World;
use egonav_stack::{Stack, Tick};
use re_sdk_types::archetypes::{Boxes3D, Cylinders3D, LineStrips3D, Points3D, Scalars, TextLog};
use re_sdk_types::components::FillMode;

use crate::entity;
use crate::rrd::{self, FUTURE_Z, RrdFile, SIM_TIME, color, quaternion};

/// Colours of the clusters of collision-free candidates (the controller makes three).
pub const CLUSTER_COLORS: [[u8; 3]; 6] =
    [[31, 119, 180], [44, 160, 44], [148, 103, 189], [23, 190, 207], [188, 189, 34], [140, 86, 75]];
/// Colour of the executed candidate.
pub const CHOSEN_COLOR: [u8; 3] = [255, 127, 14];
/// Colour (and opacity) of candidates dropped as colliding.
pub const COLLIDING_COLOR: [u8; 3] = [150, 150, 150];
const COLLIDING_ALPHA: u8 = 60;
/// Opacity of glass in the scene, of 255.
pub const GLASS_ALPHA: u8 = 70;

/// How often an episode's recording keeps a camera frame by default, Hz. The bench renders 20
/// frames a second at 424 × 240; all of them would make 16 MB a simulated second.
pub const CAMERA_HZ: f64 = 2.0;

/// Records one episode, or one walk, to an `.rrd` file.
pub struct Recorder {
    file: Option<RrdFile>,
    /// The first thing that failed to log (reported by `finish`: the episode itself goes on).
    error: Option<String>,
    joints: Vec<(usize, usize)>,
    pinhole_logged: bool,
    camera_period: f64,
    next_frame_t: f64,
    last_stop: Option<&'static str>,
    trail: Vec<[f32; 3]>,
    trail_t: f64,
    interventions: Vec<[f32; 3]>,
}

impl Recorder {
    /// A recording of `name` to be written at `path` (whole, when the episode ends).
    pub fn create(path: &Path, name: &str) -> crate::Result<Self> {
        Ok(Self {
            file: Some(RrdFile::create(path, name)?),
            error: None,
            joints: Vec::new(),
            pinhole_logged: false,
            camera_period: 1.0 / CAMERA_HZ,
            next_frame_t: f64::NEG_INFINITY,
            last_stop: None,
            trail: Vec::new(),
            trail_t: 0.0,
            interventions: Vec::new(),
        })
    }

    /// Keeps camera frames at `hz` (every frame when it is at least the camera's rate; the
    /// first frame always).
    pub fn with_camera_hz(mut self, hz: f64) -> Self {
        self.camera_period = if hz > 0.0 { 1.0 / hz } else { f64::INFINITY };
        self
    }

    /// Runs `log` against the stream, keeping the first error.
    fn log(&mut self, t: Option<f64>, log: impl FnOnce(&re_sdk::RecordingStream) -> Result<(), String>) {
        if self.error.is_some() {
            return;
        }
        let Some(file) = &self.file else { return };
        let stream = file.stream();
        if let Some(t) = t {
            stream.set_duration_secs(SIM_TIME, t);
        }
        if let Err(e) = log(stream) {
            self.error = Some(e);
        }
    }
}

fn err(e: re_sdk::RecordingStreamError) -> String {
    e.to_string()
}

impl Recorder {
    /// Logs `world`'s static scene and `area`, the allowed area (`[min_x, min_y, max_x,
    /// max_y]`).
    pub fn scene(&mut self, world: &World, area: [Real; 4]) {
        let model = world.robot_model();
        self.joints = model.joints.iter().map(|j| (j.parent, j.child)).collect();
        let scene = world.scene();
        let (boxes, cylinders) = solids(&scene.solids);
        let [x0, y0, x1, y1] = area;
        let area = LineStrips3D::new([[
            [x0, y0, 0.02],
            [x1, y0, 0.02],
            [x1, y1, 0.02],
            [x0, y1, 0.02],
            [x0, y0, 0.02],
        ]])
        .with_colors([color([200, 60, 60], 255)]);
        let goal = scene.goal;
        self.log(Some(0.0), |s| {
            s.log_static(entity::WORLD, &rrd::class_annotations()).map_err(err)?;
            s.log_static(entity::VM, &rrd::class_annotations()).map_err(err)?;
            s.log_static(entity::SCENE_BOXES, &boxes).map_err(err)?;
            s.log_static(entity::SCENE_CYLINDERS, &cylinders).map_err(err)?;
            s.log_static(entity::ALLOWED_AREA, &area).map_err(err)?;
            if let Some(g) = goal {
                s.log_static(
                    entity::GOAL,
                    &Points3D::new([rrd::at_height(g, 0.05)])
                        .with_radii([0.15])
                        .with_colors([color([0, 180, 0], 255)]),
                )
                .map_err(err)?;
            }
            Ok(())
        });
    }

    /// Logs what moves: pedestrians, doors and carts, the robot's links, its trail and camera.
    pub fn world(&mut self, world: &World) {
        let links = world.link_poses();
        let origins: Vec<[f32; 3]> = links.iter().map(|p| p.translation.vector.into()).collect();
        let [x, y, _] = world.robot_planar();
        self.moving(world, Some(origins), world.camera_pose(), [x, y]);
    }

    /// Logs what moves in a walk: pedestrians, doors and carts, and the walker's trail and
    /// camera (the person carrying the rig at `world_from_rig`; the world's robot is not there).
    pub fn walker(&mut self, world: &World, world_from_rig: &Isometry3) {
        let camera = world_from_rig * world.rig().camera_mount.rig_from_optical;
        let t = world_from_rig.translation.vector;
        self.moving(world, None, camera, [t.x, t.y]);
    }

    fn moving(&mut self, world: &World, links: Option<Vec<[f32; 3]>>, camera: Isometry3, [x, y]: [Real; 2]) {
        let t = world.time();
        let (boxes, cylinders) = solids(&world.dynamic_solids());
        let robot = links.map(|origins| {
            let skeleton: Vec<[[f32; 3]; 2]> =
                self.joints.iter().filter_map(|&(a, b)| Some([*origins.get(a)?, *origins.get(b)?])).collect();
            (
                Points3D::new(origins).with_radii([0.03]).with_colors([color([90, 90, 100], 255)]),
                LineStrips3D::new(skeleton).with_colors([color([60, 60, 70], 255)]),
            )
        });
        // The path walked, a point a second (the whole strip is logged again each time).
        let trail = (t >= self.trail_t).then(|| {
            self.trail_t = t + 1.0 - 1e-9;
            self.trail.push([x, y, 0.03]);
            LineStrips3D::new([self.trail.clone()]).with_colors([color([20, 20, 20], 255)])
        });
        self.log(Some(t), |s| {
            s.log(entity::DYNAMIC_BOXES, &boxes).map_err(err)?;
            s.log(entity::DYNAMIC_CYLINDERS, &cylinders).map_err(err)?;
            if let Some((links, skeleton)) = robot {
                s.log(entity::ROBOT_LINKS, &links).map_err(err)?;
                s.log(entity::ROBOT_SKELETON, &skeleton).map_err(err)?;
            }
            if let Some(trail) = trail {
                s.log(entity::ROBOT_TRAIL, &trail).map_err(err)?;
            }
            s.log(entity::CAMERA, &rrd::transform(&camera)).map_err(err)
        });
    }

    /// Logs a camera frame at its stamp, if it is time for one (see [`Self::with_camera_hz`]).
    pub fn frame(&mut self, frame: &RgbdFrame) {
        let t = frame.stamp();
        if t < self.next_frame_t - 1e-6 {
            return;
        }
        // On the grid of the first frame; after a gap (dropped frames), from this one.
        let grid = self.next_frame_t + self.camera_period;
        self.next_frame_t = if grid.is_finite() && grid > t { grid } else { t + self.camera_period };
        let pinhole = (!self.pinhole_logged).then(|| rrd::pinhole(frame.intrinsics()));
        self.pinhole_logged = true;
        self.log(Some(frame.stamp()), |s| {
            if let Some(p) = pinhole {
                s.log_static(entity::CAMERA, &p).map_err(err)?;
            }
            rrd::log_frame(s, frame)
        });
    }

    /// Flushes and closes the file under its final name; the first logging error, if any.
    pub fn finish(&mut self) -> Result<(), String> {
        if let Some(e) = self.error.take() {
            return Err(format!("recording: {e}"));
        }
        match self.file.take() {
            Some(file) => file.finish().map(|_| ()).map_err(|e| e.to_string()),
            None => Ok(()),
        }
    }
}

impl EpisodeObserver for Recorder {
    fn start(&mut self, scenario: &Scenario, world: &World) {
        self.scene(world, scenario.allowed_area.unwrap_or(world.scene().bounds));
        Recorder::world(self, world);
    }

    fn world(&mut self, world: &World) {
        Recorder::world(self, world);
    }

    fn frame(&mut self, frame: &RgbdFrame) {
        Recorder::frame(self, frame);
    }

    fn tick(&mut self, now: f64, tick: &Tick, stack: &Stack) {
        let c = tick.command;
        let stop = tick.stop.as_ref().map(|s| s.name());
        let stop_change = (stop != self.last_stop).then(|| match &tick.stop {
            Some(cause) => TextLog::new(format!("safe stop: {cause}")).with_level("WARN"),
            None => TextLog::new("driving").with_level("INFO"),
        });
        self.last_stop = stop;
        let vm = tick.started_prediction.then(|| rrd::vm_images(stack.visual_memory()));
        let futures = tick.batch.as_ref().map(|b| futures(b, tick.selection.as_ref()));
        self.log(Some(now), |s| {
            s.log(entity::COMMAND_VX, &Scalars::single(f64::from(c.vx))).map_err(err)?;
            s.log(entity::COMMAND_VY, &Scalars::single(f64::from(c.vy))).map_err(err)?;
            s.log(entity::COMMAND_WZ, &Scalars::single(f64::from(c.wz))).map_err(err)?;
            if let Some(text) = stop_change {
                s.log(entity::STACK_LOG, &text).map_err(err)?;
            }
            if let Some((rgb, range, semantic)) = vm {
                s.log(entity::VM_RGB, &rgb).map_err(err)?;
                s.log(entity::VM_RANGE, &range).map_err(err)?;
                s.log(entity::VM_SEMANTIC, &semantic).map_err(err)?;
            }
            if let Some((candidates, chosen, intention)) = futures {
                s.log(entity::FUTURES, &candidates).map_err(err)?;
                s.log(entity::CHOSEN, &chosen).map_err(err)?;
                s.log(entity::INTENTION, &intention).map_err(err)?;
            }
            Ok(())
        });
    }

    fn takeover(&mut self, takeover: &Takeover) {
        let hit = takeover.hit.as_deref().map(|h| format!(" ({h})")).unwrap_or_default();
        let at = takeover.position.map(|[x, y]| format!(" at ({x:.2}, {y:.2})")).unwrap_or_default();
        let stage = takeover.stage.map(|s| format!(", put down to {s}")).unwrap_or_default();
        let text =
            TextLog::new(format!("intervention: {}{hit}{at}{stage}", takeover.cause)).with_level("WARN");
        if let Some([x, y]) = takeover.position {
            self.interventions.push([x as f32, y as f32, 0.1]);
        }
        let marks = Points3D::new(self.interventions.clone())
            .with_radii([0.2])
            .with_colors([color([220, 0, 0], 255)]);
        self.log(Some(takeover.t), |s| {
            s.log(entity::INTERVENTIONS, &text).map_err(err)?;
            s.log(entity::INTERVENTION_MARKS, &marks).map_err(err)
        });
    }

    fn finish(&mut self, result: &EpisodeResult) -> Result<(), String> {
        let summary = TextLog::new(format!(
            "episode ends: {:.1} m, {} interventions, {} batches",
            result.score.distance_m,
            result.score.takeovers.len(),
            result.batches
        ));
        self.log(Some(result.score.duration_s), |s| s.log(entity::STACK_LOG, &summary).map_err(err));
        Recorder::finish(self)
    }
}

/// The batch's candidates in the world, coloured by cluster (colliding ones faded), the executed
/// one, and the intention point.
fn futures(
    batch: &egonav_stack::DeliveredBatch,
    selection: Option<&egonav_rhc::Selection>,
) -> (LineStrips3D, LineStrips3D, Points3D) {
    let strips: Vec<Vec<[f32; 3]>> =
        batch.candidates.iter().map(|c| rrd::world_path(c, &batch.world_from_ego, FUTURE_Z)).collect();
    let n = strips.len();
    let cluster = selection.map_or_else(|| vec![None; n], |s| s.candidate_clusters(n));
    let colors: Vec<_> = cluster
        .iter()
        .map(|c| match c {
            Some(c) => color(CLUSTER_COLORS[c % CLUSTER_COLORS.len()], 200),
            None => color(COLLIDING_COLOR, COLLIDING_ALPHA),
        })
        .collect();
    let chosen_strip: Vec<Vec<[f32; 3]>> =
        selection.and_then(|s| strips.get(s.chosen_candidate)).map(|s| vec![s.clone()]).unwrap_or_default();
    let intention: Vec<[f32; 3]> =
        selection.map(|s| vec![rrd::at_height(s.intention_in_world, FUTURE_Z)]).unwrap_or_default();
    (
        LineStrips3D::new(strips).with_colors(colors).with_radii([0.01]),
        LineStrips3D::new(chosen_strip).with_colors([color(CHOSEN_COLOR, 255)]).with_radii([0.04]),
        Points3D::new(intention).with_radii([0.1]).with_colors([color(CHOSEN_COLOR, 255)]),
    )
}

/// One recording per episode of a suite, `DIR/<index>-<scenario>-seed<S>-r<R>.rrd`.
#[derive(Clone, Debug)]
pub struct EpisodeRecordings {
    dir: PathBuf,
}

impl EpisodeRecordings {
    /// Recordings into `dir`.
    pub fn new(dir: &Path) -> Self {
        Self { dir: dir.to_path_buf() }
    }

    /// The file of episode `id`.
    pub fn path(&self, id: &EpisodeId) -> PathBuf {
        self.dir.join(format!("{:03}-{}-seed{}-r{}.rrd", id.index, id.scenario, id.seed, id.repeat))
    }
}

impl ObserverFactory for EpisodeRecordings {
    fn observer(&self, id: &EpisodeId) -> Result<Box<dyn EpisodeObserver>, String> {
        Ok(Box::new(Recorder::create(&self.path(id), &id.label()).map_err(|e| e.to_string())?))
    }
}

/// A solid's colour: its class's, or the glass's own tint, translucent.
pub fn solid_rgba(s: &Solid) -> [u8; 4] {
    let ([r, g, b], a) =
        if s.material.glass { (s.material.color, GLASS_ALPHA) } else { (s.class.color(), 255) };
    [r, g, b, a]
}

/// Solids as rerun boxes and cylinders, coloured by class, glass translucent.
pub fn solids(solids: &[Solid]) -> (Boxes3D, Cylinders3D) {
    let (mut box_centers, mut halves, mut box_rot, mut box_colors) = (vec![], vec![], vec![], vec![]);
    let (mut cyl_centers, mut radii, mut lengths, mut cyl_colors) = (vec![], vec![], vec![], vec![]);
    for s in solids {
        let [r, g, b, a] = solid_rgba(s);
        let colour = color([r, g, b], a);
        let c = [s.center.x, s.center.y, s.center.z];
        match s.shape {
            ShapeKind::Box { half } => {
                box_centers.push(c);
                halves.push([half.x, half.y, half.z]);
                box_rot.push(quaternion(&yaw_rotation(s.yaw)));
                box_colors.push(colour);
            }
            ShapeKind::Cylinder { radius, half_height } => {
                cyl_centers.push(c);
                radii.push(radius);
                lengths.push(2.0 * half_height);
                cyl_colors.push(colour);
            }
        }
    }
    let boxes = Boxes3D::from_centers_and_half_sizes(box_centers, halves)
        .with_quaternions(box_rot)
        .with_colors(box_colors)
        .with_fill_mode(FillMode::Solid);
    let cylinders = Cylinders3D::from_lengths_and_radii(lengths, radii)
        .with_centers(cyl_centers)
        .with_colors(cyl_colors)
        .with_fill_mode(FillMode::Solid);
    (boxes, cylinders)
}

#[cfg(test)]
mod tests {
    use egonav_core::PinholeIntrinsics;

    use super::*;

    fn frame(t: f64) -> RgbdFrame {
        let k = PinholeIntrinsics::new(4, 3, 2.0, 2.0, 2.0, 1.5).unwrap();
        RgbdFrame::new(t, k, vec![[10, 20, 30]; 12], vec![1.5; 12], vec![1; 12]).unwrap()
    }

    #[test]
    fn camera_frames_are_kept_on_a_grid_at_the_recording_rate() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = Recorder::create(&dir.path().join("a.rrd"), "test").unwrap().with_camera_hz(2.0);
        let mut kept = Vec::new();
        for i in 0..=40 {
            let t = f64::from(i) * 0.05;
            let before = r.next_frame_t;
            r.frame(&frame(t));
            if r.next_frame_t != before {
                kept.push(t);
            }
        }
        let expected = [0.0, 0.5, 1.0, 1.5, 2.0];
        assert_eq!(kept.len(), expected.len(), "{kept:?}");
        assert!(kept.iter().zip(expected).all(|(a, b)| (a - b).abs() < 1e-9), "{kept:?}");
        // After a gap (frames dropped), the grid restarts at the next frame.
        r.frame(&frame(3.72));
        assert!((r.next_frame_t - 4.22).abs() < 1e-9, "{}", r.next_frame_t);
        r.finish().unwrap();
        assert!(dir.path().join("a.rrd").exists());
    }

    #[test]
    fn episode_files_are_named_by_index_scenario_seed_and_repeat() {
        let r = EpisodeRecordings::new(Path::new("out"));
        let id = EpisodeId { index: 7, scenario: "glass_corridor".into(), seed: 3, repeat: 1 };
        assert_eq!(r.path(&id), Path::new("out/007-glass_corridor-seed3-r1.rrd"));
    }

    #[test]
    fn glass_is_translucent_and_yaw_turns_about_z() {
        use egonav_core::SemanticClass;
        use egonav_core::math::{Point3, Vector3};
        use egonav_sim::geometry::Material;
        let wall = Solid {
            center: Point3::new(1.0, 2.0, 1.0),
            yaw: std::f32::consts::FRAC_PI_2,
            shape: ShapeKind::Box { half: Vector3::new(2.0, 0.1, 1.0) },
            class: SemanticClass::Wall,
            material: Material::plain([1, 2, 3]),
        };
        let glass = Solid { material: Material::GLASS, ..wall };
        assert_eq!(solid_rgba(&wall)[3], 255);
        assert_eq!(solid_rgba(&glass), [150, 200, 205, GLASS_ALPHA]);
        const { assert!(GLASS_ALPHA < 128, "see-through") };
        let q = quaternion(&yaw_rotation(wall.yaw));
        let [x, y, z, w] = q.0;
        assert!(x.abs() < 1e-6 && y.abs() < 1e-6 && (z - w).abs() < 1e-6, "90° about z: {:?}", q.0);
    }
}
