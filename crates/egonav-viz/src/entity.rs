//! The entity paths of every recording, in one place: the recorders log to them, the tests and
//! `ARCHITECTURE.md` name them. World entities are in the bench's world frame (z up, metres).

/// Root of everything placed in the world (its view coordinates, the class annotations).
pub const WORLD: &str = "world";
/// The scene's static boxes (walls, floors, furniture, glass translucent), coloured by class.
pub const SCENE_BOXES: &str = "world/scene/boxes";
/// The scene's static upright cylinders (pillars, plants).
pub const SCENE_CYLINDERS: &str = "world/scene/cylinders";
/// The area the robot may walk in (leaving it is an intervention).
pub const ALLOWED_AREA: &str = "world/scene/allowed_area";
/// The scene's goal, if it has one.
pub const GOAL: &str = "world/scene/goal";
/// What moves, boxes: door leaves, carts.
pub const DYNAMIC_BOXES: &str = "world/dynamic/boxes";
/// What moves, cylinders: pedestrians.
pub const DYNAMIC_CYLINDERS: &str = "world/dynamic/cylinders";
/// The origins of the G1's links (forward kinematics with the gait's leg pose).
pub const ROBOT_LINKS: &str = "world/robot/links";
/// The G1's joints as segments from parent to child link.
pub const ROBOT_SKELETON: &str = "world/robot/skeleton";
/// The path the robot (or the walker) walked so far, a point a second.
pub const ROBOT_TRAIL: &str = "world/robot/trail";
/// The chest camera: its pose (`world_from_optical`) and pinhole; its images below.
pub const CAMERA: &str = "world/camera";
/// The camera's colour image.
pub const CAMERA_RGB: &str = "world/camera/rgb";
/// The camera's depth image, metres.
pub const CAMERA_DEPTH: &str = "world/camera/depth";
/// The camera's semantic labels (class ids, coloured by the annotation context).
pub const CAMERA_SEMANTIC: &str = "world/camera/semantic";
/// The candidate futures of the last batch: coloured by cluster, colliding ones faded.
pub const FUTURES: &str = "world/futures/candidates";
/// The candidate the controller executes (the winning cluster's medoid).
pub const CHOSEN: &str = "world/futures/chosen";
/// The controller's intention point.
pub const INTENTION: &str = "world/futures/intention";
/// The past trajectory of an evaluation window.
pub const PAST: &str = "world/futures/past";
/// Each row's futures of an evaluation window, `world/eval/<row>`.
pub const EVAL_ROWS: &str = "world/eval";
/// The true future of an evaluation window.
pub const TRUTH: &str = "world/futures/truth";
/// Where the operator took over.
pub const INTERVENTION_MARKS: &str = "world/interventions";
/// The operator's interventions as events, with their cause and what was hit.
pub const INTERVENTIONS: &str = "events/interventions";
/// The stack's safe stops and resumptions, and the episode's summary.
pub const STACK_LOG: &str = "events/stack";
/// Commanded forward velocity, m/s.
pub const COMMAND_VX: &str = "stack/command/vx";
/// Commanded lateral velocity, m/s.
pub const COMMAND_VY: &str = "stack/command/vy";
/// Commanded yaw rate, rad/s.
pub const COMMAND_WZ: &str = "stack/command/wz";
/// The visual memory's channels (and their class annotations).
pub const VM: &str = "stack/vm";
/// The visual memory's colour channels (360° panorama, 180 × 360).
pub const VM_RGB: &str = "stack/vm/rgb";
/// The visual memory's range channel, metres.
pub const VM_RANGE: &str = "stack/vm/range";
/// The visual memory's semantic channel.
pub const VM_SEMANTIC: &str = "stack/vm/semantic";
