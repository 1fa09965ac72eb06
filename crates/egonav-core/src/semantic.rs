//! The eight semantic classes of the paper, in their fixed index order (DESIGN.md §4), and sets of
//! them for class-filtered queries.

use std::fmt;

/// A per-pixel semantic label. The discriminant is the class index stored in images, panoramas and
/// tensors; it never changes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum SemanticClass {
    /// Walkable floor and ground.
    Ground = 0,
    /// Stairs, up or down.
    Stair = 1,
    /// Doors, open or closed.
    Door = 2,
    /// Walls (glass walls too, when the segmenter labels them).
    Wall = 3,
    /// Static obstacles: furniture, cabinets, pillars.
    Obstacle = 4,
    /// Things that move: people, vehicles, animals, moved objects.
    Movable = 5,
    /// Rough ground: grass, gravel, uneven patches.
    RoughGround = 6,
    /// Anything the segmenter could not label.
    Unlabeled = 7,
}

impl SemanticClass {
    /// Number of classes.
    pub const COUNT: usize = 8;

    /// All classes in index order.
    pub const ALL: [Self; Self::COUNT] = [
        Self::Ground,
        Self::Stair,
        Self::Door,
        Self::Wall,
        Self::Obstacle,
        Self::Movable,
        Self::RoughGround,
        Self::Unlabeled,
    ];

    /// The class index (0..8).
    pub const fn index(self) -> u8 {
        self as u8
    }

    /// The class with this index, if any.
    pub fn from_index(index: u8) -> Option<Self> {
        Self::ALL.get(usize::from(index)).copied()
    }

    /// The snake_case name used in config files and legends.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Ground => "ground",
            Self::Stair => "stair",
            Self::Door => "door",
            Self::Wall => "wall",
            Self::Obstacle => "obstacle",
            Self::Movable => "movable",
            Self::RoughGround => "rough_ground",
            Self::Unlabeled => "unlabeled",
        }
    }

    /// Parses a name as written by [`Self::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The class's colour in every picture of labels: the rendered semantic images, the scene
    /// and episode maps, the VM figure and the rerun recordings (one palette; maps draw glass in
    /// their own cyan).
    pub const fn color(self) -> [u8; 3] {
        match self {
            Self::Ground => [235, 235, 230],
            Self::Stair => [240, 150, 40],
            Self::Door => [150, 90, 40],
            Self::Wall => [70, 70, 75],
            Self::Obstacle => [70, 110, 200],
            Self::Movable => [220, 40, 40],
            Self::RoughGround => [120, 170, 80],
            Self::Unlabeled => [160, 160, 160],
        }
    }
}

impl fmt::Display for SemanticClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A set of semantic classes, as a bit mask over class indices.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct ClassSet(u8);

impl ClassSet {
    /// No class.
    pub const EMPTY: Self = Self(0);
    /// Every class.
    pub const ALL: Self = Self(0xff);
    /// The static classes the paper's collision-free score counts: ground, stairs, walls, rough
    /// terrain, and static obstacles; doors and movable things are excluded.
    pub const STATIC: Self = Self::of(&[
        SemanticClass::Ground,
        SemanticClass::Stair,
        SemanticClass::Wall,
        SemanticClass::Obstacle,
        SemanticClass::RoughGround,
    ]);
    /// Everything a walking robot must not touch above the floor: walls, obstacles, doors and
    /// movable things (and unlabeled returns, to be safe).
    pub const OBSTACLES: Self = Self::of(&[
        SemanticClass::Door,
        SemanticClass::Wall,
        SemanticClass::Obstacle,
        SemanticClass::Movable,
        SemanticClass::Unlabeled,
    ]);

    /// The set of the given classes.
    pub const fn of(classes: &[SemanticClass]) -> Self {
        let mut bits = 0u8;
        let mut i = 0;
        while i < classes.len() {
            bits |= 1 << classes[i] as u8;
            i += 1;
        }
        Self(bits)
    }

    /// Whether the class with this index is in the set (indices ≥ 8 never are).
    pub const fn contains_index(self, index: u8) -> bool {
        index < 8 && self.0 & (1 << index) != 0
    }

    /// Whether `class` is in the set.
    pub const fn contains(self, class: SemanticClass) -> bool {
        self.contains_index(class as u8)
    }

    /// The set with `class` added.
    #[must_use]
    pub const fn with(self, class: SemanticClass) -> Self {
        Self(self.0 | 1 << class as u8)
    }

    /// The classes in the set, in index order.
    pub fn iter(self) -> impl Iterator<Item = SemanticClass> {
        SemanticClass::ALL.into_iter().filter(move |c| self.contains(*c))
    }

    /// Parses a list of class names.
    pub fn from_names<'a>(names: impl IntoIterator<Item = &'a str>) -> Result<Self, String> {
        names.into_iter().try_fold(Self::EMPTY, |set, name| {
            SemanticClass::from_name(name).map(|c| set.with(c)).ok_or_else(|| {
                let known: Vec<_> = SemanticClass::ALL.iter().map(|c| c.name()).collect();
                format!("unknown semantic class {name:?} (known: {})", known.join(", "))
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_has_its_own_colour() {
        let mut colours: Vec<[u8; 3]> = SemanticClass::ALL.iter().map(|c| c.color()).collect();
        colours.sort_unstable();
        colours.dedup();
        assert_eq!(colours.len(), SemanticClass::COUNT, "a legend must tell every class apart");
    }

    #[test]
    fn order_is_the_papers() {
        let names: Vec<_> = SemanticClass::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(
            names,
            ["ground", "stair", "door", "wall", "obstacle", "movable", "rough_ground", "unlabeled"]
        );
        for (i, c) in SemanticClass::ALL.iter().enumerate() {
            assert_eq!(usize::from(c.index()), i);
            assert_eq!(SemanticClass::from_index(i as u8), Some(*c));
        }
        assert_eq!(SemanticClass::from_index(8), None);
    }

    #[test]
    fn class_sets() {
        assert!(ClassSet::STATIC.contains(SemanticClass::Wall));
        assert!(!ClassSet::STATIC.contains(SemanticClass::Door));
        assert!(!ClassSet::STATIC.contains(SemanticClass::Movable));
        assert!(!ClassSet::STATIC.contains_index(200));
        let set = ClassSet::from_names(["wall", "door"]).unwrap();
        assert_eq!(set.iter().collect::<Vec<_>>(), [SemanticClass::Door, SemanticClass::Wall]);
        assert!(ClassSet::from_names(["walls"]).unwrap_err().contains("walls"));
    }
}
