//! The static world: a grid of city blocks (built blocks with facades, sidewalks, poles,
//! signs and traffic lights; park blocks with a terrain verge and tree rows), the streets
//! between them, the facade modules (some repeated: perceptual aliasing), the parked cars
//! and pedestrians of each capture, and the feature landmarks on all surfaces.
//!
//! Frame: `x` east, `y` north, `z` up, metres. Street centre lines lie at `x = i * pitch`
//! and `y = j * pitch`; block cell `(bi, bj)` spans `[bi * pitch, (bi + 1) * pitch]` in x
//! (the block itself, `block_size` wide, is centred in it, with half a street around).

use glam::{DVec2, DVec3};
use semloc::rng::SplitMix64;

use super::scene::{Primitive, Scene, Shape};

/// Cityscapes trainIds used by the world.
pub mod class {
    /// road
    pub const ROAD: u8 = 0;
    /// sidewalk
    pub const SIDEWALK: u8 = 1;
    /// building
    pub const BUILDING: u8 = 2;
    /// pole
    pub const POLE: u8 = 5;
    /// traffic light
    pub const TRAFFIC_LIGHT: u8 = 6;
    /// traffic sign
    pub const TRAFFIC_SIGN: u8 = 7;
    /// vegetation
    pub const VEGETATION: u8 = 8;
    /// terrain
    pub const TERRAIN: u8 = 9;
    /// wall
    pub const WALL: u8 = 3;
    /// sky
    pub const SKY: u8 = 10;
    /// person
    pub const PERSON: u8 = 11;
    /// car
    pub const CAR: u8 = 13;
}

/// Parameters of the world layout and its feature densities.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldConfig {
    /// Blocks spanned by the route in x (the world adds one ring of blocks around).
    pub route_blocks_x: u32,
    /// Blocks spanned by the route in y.
    pub route_blocks_y: u32,
    /// Side of a block in metres.
    pub block_size: f64,
    /// Half-width of the roadway (kerb to kerb / 2, parking lanes included), metres.
    pub road_half_width: f64,
    /// Sidewalk (or verge) width, metres.
    pub sidewalk_width: f64,
    /// Probability that a block without an aliased module is a park.
    pub park_fraction: f64,
    /// Feature density on facades, landmarks per square metre.
    pub facade_density: f64,
    /// Number of aliased facade modules (each repeated at `alias_copies` places).
    pub alias_groups: u32,
    /// Places per aliased module.
    pub alias_copies: u32,
    /// Width and height of an aliased module, metres.
    pub alias_size: [f64; 2],
    /// Feature density on aliased modules (chain-store fronts: glazing and cladding with
    /// few but high-contrast, lit features), landmarks per square metre.
    pub alias_density: f64,
}

impl WorldConfig {
    /// Distance between neighbouring street centre lines.
    pub fn pitch(&self) -> f64 {
        self.block_size + 2.0 * self.street_half_width()
    }

    /// Half-width of a street (road plus one sidewalk).
    pub fn street_half_width(&self) -> f64 {
        self.road_half_width + self.sidewalk_width
    }
}

/// What a block is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockKind {
    /// Buildings on all four sides, sidewalks, street furniture.
    Built,
    /// Terrain with tree rows along a verge.
    Park,
}

/// A block side: `0` south (faces -y), `1` north (+y), `2` west (-x), `3` east (+x).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SideRef {
    /// Block cell x index.
    pub bi: i32,
    /// Block cell y index.
    pub bj: i32,
    /// Side index.
    pub side: u8,
}

/// The surroundings of one copy of an aliased module. The copies of a module cycle
/// through the settings, so that the map around a wrong copy projects onto other classes
/// than the query sees (what the semantic score measures).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AliasSetting {
    /// In a built row: neighbouring facades, sidewalk, lamps and signs.
    Row,
    /// A free-standing pavilion in a park: terrain verge and trees on both sides.
    Pavilion,
    /// A stand-alone store behind a low boundary wall on a built block (a retail yard):
    /// wall and open sky beside it, sidewalk, lamps and signs in front.
    Yard,
}

impl AliasSetting {
    /// The settings in the order the copies of a module take them.
    pub const CYCLE: [AliasSetting; 3] = [AliasSetting::Row, AliasSetting::Pavilion, AliasSetting::Yard];

    /// The block kind the setting needs.
    pub fn block_kind(self) -> BlockKind {
        match self {
            AliasSetting::Row | AliasSetting::Yard => BlockKind::Built,
            AliasSetting::Pavilion => BlockKind::Park,
        }
    }
}

/// Where an aliased module was placed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AliasPlacement {
    /// Module group.
    pub group: u32,
    /// The side it stands on.
    pub side: SideRef,
    /// The kind of block around it.
    pub kind: BlockKind,
    /// Its surroundings.
    pub setting: AliasSetting,
    /// Distance of the module's left end from the left end of the side (seen from the
    /// street), metres.
    pub offset: f64,
    /// Centre of the module's facade on the ground.
    pub center: DVec2,
}

/// Static surfaces closer than this to a street lamp (on the ground) are lit at night, metres.
pub const LAMP_LIGHT_RADIUS: f64 = 4.0;

/// Height of a yard's boundary wall, metres.
pub const YARD_WALL_HEIGHT: f64 = 2.2;

/// Feature density on boundary walls, landmarks per square metre.
pub const WALL_DENSITY: f64 = 1.5;

/// Who owns a landmark: the static world, or the dynamic objects of one capture.
pub const SET_STATIC: u8 = 0;
/// The database capture's dynamic objects.
pub const SET_DATABASE: u8 = 1;
/// The dynamic objects of query condition `c` are in set `SET_QUERY_BASE + c`.
pub const SET_QUERY_BASE: u8 = 2;

/// A feature landmark on a surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landmark {
    /// World position.
    pub pos: DVec3,
    /// Outward surface normal (unit).
    pub normal: DVec3,
    /// Cityscapes trainId of its surface.
    pub class: u8,
    /// Owner set ([`SET_STATIC`], [`SET_DATABASE`], `SET_QUERY_BASE + c`).
    pub set: u8,
    /// Whether the landmark belongs to an aliased module (its appearance repeats).
    pub aliased: bool,
    /// Whether the surface is lit at night: the aliased modules (illuminated chain-store
    /// fronts) and static surfaces within [`LAMP_LIGHT_RADIUS`] of a street lamp.
    pub lit: bool,
    /// Appearance key: descriptor and visual word derive from it. Copies of an aliased
    /// module share keys.
    pub key: u64,
    /// Reference detection range in metres (the SIFT scale at which it is found).
    pub range: f32,
}

/// A street segment as a sorted node pair `((i0, j0), (i1, j1))`, `i0 <= i1, j0 <= j1`.
pub type StreetEdge = ((i32, i32), (i32, i32));

/// The generated world.
pub struct World {
    /// Its parameters.
    pub config: WorldConfig,
    /// Block cells `(bi, bj)` for `bi in -1..=route_blocks_x`, row-major from `(-1, -1)`.
    pub blocks: Vec<BlockKind>,
    /// Static primitives (buildings, poles, signs, trees).
    pub static_primitives: Vec<Primitive>,
    /// Dynamic primitives (cars, people) per set (index = set id; set 0 is empty).
    pub dynamic_primitives: Vec<Vec<Primitive>>,
    /// All landmarks.
    pub landmarks: Vec<Landmark>,
    /// Aliased module placements.
    pub aliases: Vec<AliasPlacement>,
    /// Route street segments.
    pub route_edges: Vec<StreetEdge>,
}

/// Deterministic 64-bit hash of two values.
pub fn mix(a: u64, b: u64) -> u64 {
    SplitMix64::for_stream(a, b).next_u64()
}

fn uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.next_f64()
}

impl World {
    /// The block kind of cell `(bi, bj)`, `None` outside the world.
    pub fn block(&self, bi: i32, bj: i32) -> Option<BlockKind> {
        let nx = self.config.route_blocks_x as i32 + 2;
        let ny = self.config.route_blocks_y as i32 + 2;
        let (x, y) = (bi + 1, bj + 1);
        if x < 0 || y < 0 || x >= nx || y >= ny {
            return None;
        }
        self.blocks.get((y * nx + x) as usize).copied()
    }

    /// World extent on the ground `(min, max)`.
    pub fn extent(&self) -> (DVec2, DVec2) {
        let p = self.config.pitch();
        (
            DVec2::splat(-p),
            DVec2::new(f64::from(self.config.route_blocks_x + 1) * p, f64::from(self.config.route_blocks_y + 1) * p),
        )
    }

    /// The class of the ground at `(x, y)`: road, sidewalk (built blocks) or terrain.
    pub fn ground_class(&self, x: f64, y: f64) -> u8 {
        let p = self.config.pitch();
        let bi = (x / p).floor();
        let bj = (y / p).floor();
        let Some(kind) = self.block(bi as i32, bj as i32) else {
            return class::TERRAIN;
        };
        let lx = x - bi * p;
        let ly = y - bj * p;
        let d = lx.min(p - lx).min(ly).min(p - ly);
        if d < self.config.road_half_width {
            class::ROAD
        } else if kind == BlockKind::Built && d < self.config.street_half_width() + 0.5 {
            class::SIDEWALK
        } else {
            class::TERRAIN
        }
    }

    /// The scene of one capture: static primitives plus the dynamic objects of `set`.
    pub fn scene(&self, set: u8) -> Scene {
        let mut prims = self.static_primitives.clone();
        if let Some(d) = self.dynamic_primitives.get(usize::from(set)) {
            prims.extend_from_slice(d);
        }
        Scene::new(prims, 8.0)
    }
}

/// The geometry of one block side.
struct SideFrame {
    /// Start and end of the side line on the ground (left to right seen from the street).
    start: DVec2,
    /// Unit direction along the side, left to right seen from the street.
    along: DVec2,
    /// Outward normal (towards the street).
    normal: DVec2,
    /// Length.
    length: f64,
}

fn side_frame(cfg: &WorldConfig, s: SideRef) -> SideFrame {
    let p = cfg.pitch();
    let h = cfg.street_half_width();
    let x0 = f64::from(s.bi) * p + h;
    let x1 = f64::from(s.bi + 1) * p - h;
    let y0 = f64::from(s.bj) * p + h;
    let y1 = f64::from(s.bj + 1) * p - h;
    // Seen from the street, facing the side, `along` points to the viewer's right.
    let (start, along, normal) = match s.side {
        0 => (DVec2::new(x0, y0), DVec2::X, -DVec2::Y),
        1 => (DVec2::new(x1, y1), -DVec2::X, DVec2::Y),
        2 => (DVec2::new(x0, y1), -DVec2::Y, -DVec2::X),
        _ => (DVec2::new(x1, y0), DVec2::Y, DVec2::X),
    };
    SideFrame { start, along, normal, length: cfg.block_size }
}

/// The street segment a side faces, as a sorted node pair.
fn side_street(s: SideRef) -> StreetEdge {
    match s.side {
        0 => ((s.bi, s.bj), (s.bi + 1, s.bj)),
        1 => ((s.bi, s.bj + 1), (s.bi + 1, s.bj + 1)),
        2 => ((s.bi, s.bj), (s.bi, s.bj + 1)),
        _ => ((s.bi + 1, s.bj), (s.bi + 1, s.bj + 1)),
    }
}

fn axis_box(a: DVec2, b: DVec2, z0: f64, z1: f64) -> Shape {
    Shape::Box { min: DVec3::new(a.x.min(b.x), a.y.min(b.y), z0), max: DVec3::new(a.x.max(b.x), a.y.max(b.y), z1) }
}

/// What a landmark stands on: its class, its owner set and whether it is aliased.
#[derive(Clone, Copy)]
struct Surface {
    class: u8,
    set: u8,
    aliased: bool,
}

impl Surface {
    /// A static, non-aliased surface of `class`.
    fn fixed(class: u8) -> Self {
        Self { class, set: SET_STATIC, aliased: false }
    }
}

/// A vertical face `origin + u * along + v * up`, `u in [0, w]`, `v in [0, h]`, facing
/// `normal`.
#[derive(Clone, Copy)]
struct Face {
    origin: DVec2,
    along: DVec2,
    normal: DVec2,
    w: f64,
    h: f64,
}

/// A vertical cylinder: its axis on the ground, radius and height range.
#[derive(Clone, Copy)]
struct Cylinder {
    center: DVec2,
    radius: f64,
    z0: f64,
    z1: f64,
}

/// A thin panel (sign, traffic light) facing `facing`, a unit axis direction on the ground.
#[derive(Clone, Copy)]
struct Panel {
    center: DVec2,
    facing: DVec2,
    half_w: f64,
    z0: f64,
    z1: f64,
}

/// Builds landmarks and primitives.
struct Builder<'a> {
    cfg: &'a WorldConfig,
    seed: u64,
    prims: Vec<Primitive>,
    dynamic: Vec<Vec<Primitive>>,
    landmarks: Vec<Landmark>,
    /// Street lamp positions on the ground.
    lamps: Vec<DVec2>,
}

impl Builder<'_> {
    fn landmark(&mut self, surface: Surface, pos: DVec3, normal: DVec3, key: u64, range: f32) {
        let Surface { class, set, aliased } = surface;
        self.landmarks.push(Landmark { pos, normal, class, set, aliased, lit: aliased, key, range });
    }

    /// A boundary wall along a side between `u0` and `u1`, with features on its street face.
    fn wall(&mut self, f: &SideFrame, u0: f64, u1: f64, key: u64) {
        let a = f.start + f.along * u0;
        let b = f.start + f.along * u1 - f.normal * 0.3;
        self.prims.push(Primitive { shape: axis_box(a, b, 0.0, YARD_WALL_HEIGHT), class: class::WALL });
        let mut rng = SplitMix64::new(mix(key, 0x3A11));
        let count = ((u1 - u0) * YARD_WALL_HEIGHT * WALL_DENSITY).round() as usize;
        let n = DVec3::new(f.normal.x, f.normal.y, 0.0);
        for k in 0..count {
            let g = f.start + f.along * uniform(&mut rng, u0 + 0.05, u1 - 0.05);
            let z = uniform(&mut rng, 0.2, YARD_WALL_HEIGHT - 0.05);
            let range = uniform(&mut rng, 10.0, 35.0) as f32;
            self.landmark(Surface::fixed(class::WALL), DVec3::new(g.x, g.y, z), n, mix(key, k as u64), range);
        }
    }

    /// Facade module: points on `face` (`v` from 0.3), laid out from `module_key` alone (so
    /// copies are identical).
    fn facade(&mut self, face: Face, module_key: u64, aliased: bool) {
        let Face { origin, along, normal, w, h } = face;
        let mut rng = SplitMix64::new(mix(module_key, 0xFACADE));
        let density = if aliased { self.cfg.alias_density } else { self.cfg.facade_density };
        let count = (w * h * density).round() as usize;
        // Windows: a regular grid of openings whose corners attract features, plus texture.
        let win_dx = uniform(&mut rng, 2.5, 4.0);
        let win_dz = uniform(&mut rng, 2.8, 3.6);
        let n = DVec3::new(normal.x, normal.y, 0.0);
        let surface = Surface { class: class::BUILDING, set: SET_STATIC, aliased };
        for k in 0..count {
            let (u, v) = if rng.next_f64() < 0.5 {
                let cols = (w / win_dx).floor().max(1.0);
                let rows = ((h - 1.0) / win_dz).floor().max(1.0);
                let c = f64::from(rng.below(cols as u32));
                let r = f64::from(rng.below(rows as u32));
                let corner_u = if rng.next_f64() < 0.5 { 0.3 } else { win_dx - 0.3 };
                let corner_v = if rng.next_f64() < 0.5 { 0.8 } else { win_dz - 0.6 };
                (
                    (c * win_dx + corner_u + 0.05 * rng.normal()).clamp(0.05, w - 0.05),
                    (r * win_dz + corner_v + 0.05 * rng.normal()).clamp(0.3, h - 0.05),
                )
            } else {
                (uniform(&mut rng, 0.05, w - 0.05), uniform(&mut rng, 0.3, h - 0.05))
            };
            let g = origin + along * u;
            let range = uniform(&mut rng, 18.0, 50.0) as f32;
            self.landmark(surface, DVec3::new(g.x, g.y, v), n, mix(module_key, k as u64), range);
        }
    }

    /// A building box whose street face spans `[a, a + w * along]`, `depth` metres deep.
    fn building(&mut self, f: &SideFrame, u0: f64, [w, depth, h]: [f64; 3], module_key: u64, aliased: bool) {
        let a = f.start + f.along * u0;
        let b = a + f.along * w - f.normal * depth;
        self.prims.push(Primitive { shape: axis_box(a, b, 0.0, h), class: class::BUILDING });
        self.facade(Face { origin: a, along: f.along, normal: f.normal, w, h }, module_key, aliased);
    }

    /// `count` landmarks on the mantle of `cyl`, ranges uniform in `range`.
    fn cylinder_points(&mut self, cyl: Cylinder, count: usize, surface: Surface, key: u64, range: [f64; 2]) {
        let mut rng = SplitMix64::new(mix(key, 0xC1));
        for k in 0..count {
            let a = std::f64::consts::TAU * rng.next_f64();
            let n = DVec3::new(a.cos(), a.sin(), 0.0);
            let pos = DVec3::new(cyl.center.x, cyl.center.y, uniform(&mut rng, cyl.z0, cyl.z1)) + n * cyl.radius;
            let r = uniform(&mut rng, range[0], range[1]) as f32;
            self.landmark(surface, pos, n, mix(key, k as u64), r);
        }
    }

    fn pole(&mut self, at: DVec2, h: f64, key: u64) {
        self.prims.push(Primitive {
            shape: Shape::Cylinder { center: at, radius: 0.12, z0: 0.0, z1: h },
            class: class::POLE,
        });
        let cyl = Cylinder { center: at, radius: 0.12, z0: 0.5, z1: h };
        self.cylinder_points(cyl, (h * 1.2) as usize, Surface::fixed(class::POLE), key, [10.0, 35.0]);
    }

    /// A thin panel of class `class_id` with `count` landmarks on its two faces.
    fn panel(&mut self, panel: Panel, class_id: u8, count: usize, key: u64) {
        let Panel { center, facing, half_w, z0, z1 } = panel;
        let side = DVec2::new(-facing.y, facing.x);
        let a = center - side * half_w - facing * 0.05;
        let b = center + side * half_w + facing * 0.05;
        self.prims.push(Primitive { shape: axis_box(a, b, z0, z1), class: class_id });
        let mut rng = SplitMix64::new(mix(key, 0xA1));
        for k in 0..count {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            let g = center + facing * (0.05 * s) + side * uniform(&mut rng, -half_w, half_w);
            let pos = DVec3::new(g.x, g.y, uniform(&mut rng, z0, z1));
            let n = DVec3::new(facing.x * s, facing.y * s, 0.0);
            let range = uniform(&mut rng, 10.0, 35.0) as f32;
            self.landmark(Surface::fixed(class_id), pos, n, mix(key, k as u64), range);
        }
    }

    fn tree(&mut self, at: DVec2, key: u64) {
        let mut rng = SplitMix64::new(mix(key, 0x7EE));
        let crown_r = uniform(&mut rng, 1.8, 2.8);
        let crown_z0 = uniform(&mut rng, 2.2, 2.8);
        let crown_z1 = crown_z0 + uniform(&mut rng, 3.5, 5.5);
        self.prims.push(Primitive {
            shape: Shape::Cylinder { center: at, radius: 0.2, z0: 0.0, z1: crown_z0 },
            class: class::VEGETATION,
        });
        self.prims.push(Primitive {
            shape: Shape::Cylinder { center: at, radius: crown_r, z0: crown_z0, z1: crown_z1 },
            class: class::VEGETATION,
        });
        let area = std::f64::consts::TAU * crown_r * (crown_z1 - crown_z0);
        let vegetation = Surface::fixed(class::VEGETATION);
        let crown = Cylinder { center: at, radius: crown_r, z0: crown_z0 + 0.05, z1: crown_z1 - 0.05 };
        self.cylinder_points(crown, (area * 1.2) as usize, vegetation, mix(key, 1), [15.0, 40.0]);
        let trunk = Cylinder { center: at, radius: 0.2, z0: 0.3, z1: crown_z0 - 0.1 };
        self.cylinder_points(trunk, 3, vegetation, mix(key, 2), [8.0, 25.0]);
    }

    /// Ground features in front of a side: the strip `start + u * along + v * normal`,
    /// `u in [0, length]`, `v in [v0, v1]`.
    fn ground_points(&mut self, f: &SideFrame, [v0, v1]: [f64; 2], density: f64, class_id: u8, key: u64) {
        let mut rng = SplitMix64::new(mix(key, 0x6D));
        let count = (f.length * (v1 - v0).abs() * density).round() as usize;
        for k in 0..count {
            let g = f.start + f.along * uniform(&mut rng, 0.0, f.length) + f.normal * uniform(&mut rng, v0, v1);
            let range = uniform(&mut rng, 8.0, 25.0) as f32;
            self.landmark(Surface::fixed(class_id), DVec3::new(g.x, g.y, 0.0), DVec3::Z, mix(key, k as u64), range);
        }
    }

    /// Cars parked along a side, and people on its sidewalk, for capture `set`.
    fn dynamic_objects(&mut self, f: &SideFrame, kind: BlockKind, set: u8, key: u64) {
        let mut rng = SplitMix64::new(mix(key, u64::from(set)));
        let kerb = f.start + f.normal * self.cfg.sidewalk_width;
        let mut u = uniform(&mut rng, 0.5, 4.0);
        while u + 4.4 < f.length {
            if rng.next_f64() < 0.4 {
                self.parked_car(
                    f,
                    kerb + f.along * (u + 2.2) + f.normal * 1.0,
                    set,
                    mix(key, mix(u64::from(set), u.to_bits())),
                );
            }
            u += uniform(&mut rng, 5.5, 8.0);
        }
        if kind == BlockKind::Built {
            let mut u = uniform(&mut rng, 0.0, 10.0);
            while u < f.length {
                let at = f.start + f.along * u + f.normal * uniform(&mut rng, 0.5, self.cfg.sidewalk_width - 0.5);
                let person = Primitive {
                    shape: Shape::Cylinder { center: at, radius: 0.3, z0: 0.0, z1: 1.75 },
                    class: class::PERSON,
                };
                self.dynamic[usize::from(set)].push(person);
                let pk = mix(key, mix(u64::from(set) + 100, u.to_bits()));
                let body = Cylinder { center: at, radius: 0.3, z0: 0.2, z1: 1.7 };
                self.cylinder_points(body, 6, Surface { class: class::PERSON, set, aliased: false }, pk, [8.0, 25.0]);
                u += uniform(&mut rng, 8.0, 30.0);
            }
        }
    }

    /// A car centred at `c` along the side, of capture `set`, with features on the
    /// street-facing side, both ends and the roof edge.
    fn parked_car(&mut self, f: &SideFrame, c: DVec2, set: u8, car_key: u64) {
        let half = f.along.abs() * 2.2 + f.normal.abs() * 0.9;
        let shape = axis_box(c - half, c + half, 0.0, 1.5);
        self.dynamic[usize::from(set)].push(Primitive { shape, class: class::CAR });
        let mut r2 = SplitMix64::new(car_key);
        let surface = Surface { class: class::CAR, set, aliased: false };
        for k in 0..28u64 {
            let (pos, n) = match k % 4 {
                0 | 1 => {
                    let g = c + f.normal * 0.9 + f.along * uniform(&mut r2, -2.2, 2.2);
                    (DVec3::new(g.x, g.y, uniform(&mut r2, 0.3, 1.45)), DVec3::new(f.normal.x, f.normal.y, 0.0))
                }
                2 => {
                    let s = if r2.next_f64() < 0.5 { 1.0 } else { -1.0 };
                    let g = c + f.along * (2.2 * s) + f.normal * uniform(&mut r2, -0.9, 0.9);
                    (DVec3::new(g.x, g.y, uniform(&mut r2, 0.3, 1.45)), DVec3::new(f.along.x * s, f.along.y * s, 0.0))
                }
                _ => {
                    let g = c + f.along * uniform(&mut r2, -2.2, 2.2) + f.normal * uniform(&mut r2, -0.9, 0.9);
                    (DVec3::new(g.x, g.y, 1.5), DVec3::Z)
                }
            };
            let range = uniform(&mut r2, 10.0, 30.0) as f32;
            self.landmark(surface, pos, n, mix(car_key, k), range);
        }
    }

    /// One block cell: its four sides in order (south and north first: their corner
    /// buildings' depths tell the west and east rows where to start and end).
    fn block(&mut self, bi: i32, bj: i32, kind: BlockKind, aliases: &[AliasPlacement], sets: u8) {
        let block_key = mix(self.seed, mix(bi as u64, bj as u64));
        let mut rng = SplitMix64::new(block_key);
        // Depths of the south and north rows' corner buildings, so the west and east
        // rows close the corners.
        let mut corner_depth = [[0.0f64; 2]; 2];
        for side in 0..4u8 {
            let sref = SideRef { bi, bj, side };
            let f = side_frame(self.cfg, sref);
            let side_key = mix(block_key, u64::from(side));
            let alias = aliases.iter().find(|a| a.side == sref).copied();
            let span = if side < 2 {
                (0.0, f.length)
            } else {
                // West side runs from the north row to the south row, east side the other way.
                let (d_start, d_end) = if side == 2 {
                    (corner_depth[1][1], corner_depth[0][0])
                } else {
                    (corner_depth[0][1], corner_depth[1][0])
                };
                (d_start, f.length - d_end)
            };
            let [alias_w, alias_h] = self.cfg.alias_size;
            if let Some(a) = alias {
                let module_key = mix(0xA11A5, u64::from(a.group) + mix(self.seed, 1));
                self.building(&f, a.offset, [alias_w, 10.0, alias_h], module_key, true);
            }
            let s =
                BlockSide { f, side, key: side_key, alias, alias_span: alias.map(|a| (a.offset, a.offset + alias_w)) };
            match kind {
                BlockKind::Built => {
                    self.built_facades(&s, span, &mut rng, &mut corner_depth);
                    self.street_furniture(&s, &mut rng);
                }
                BlockKind::Park => self.park_side(&s, &mut rng),
            }
            for set in 1..sets {
                self.dynamic_objects(&s.f, kind, set, side_key);
            }
        }
    }

    /// The facades of a built side between `span.0` and `span.1`, around its aliased
    /// module (a yard's wall instead, when the module stands in a yard).
    fn built_facades(
        &mut self,
        s: &BlockSide,
        span: (f64, f64),
        rng: &mut SplitMix64,
        corner_depth: &mut [[f64; 2]; 2],
    ) {
        let (f, side) = (&s.f, s.side);
        let spans: Vec<(f64, f64)> = match s.alias_span {
            Some((a0, a1)) => vec![(span.0, a0), (a1, span.1)],
            None => vec![span],
        };
        let yard = s.alias.is_some_and(|a| a.setting == AliasSetting::Yard);
        for (si, (s0, s1)) in spans.into_iter().enumerate() {
            if yard {
                if s1 - s0 > 0.5 {
                    self.wall(f, s0, s1, mix(s.key, 0x3A + si as u64));
                }
                continue;
            }
            let mut u = s0;
            let mut seg = 0u64;
            while s1 - u > 0.5 {
                let mut w = uniform(rng, 8.0, 18.0);
                if s1 - u - w < 6.0 {
                    w = s1 - u;
                }
                let depth = uniform(rng, 10.0, 16.0);
                let h = uniform(rng, 8.0, 22.0);
                let module_key = mix(s.key, si as u64 * 1000 + seg);
                self.building(f, u, [w, depth, h], module_key, false);
                if side < 2 && u <= 1e-9 {
                    corner_depth[usize::from(side)][0] = depth;
                    let end =
                        Face { origin: f.start - f.normal * depth, along: f.normal, normal: -f.along, w: depth, h };
                    self.facade(end, mix(module_key, 77), false);
                }
                if side < 2 && (u + w - f.length).abs() < 1e-6 {
                    corner_depth[usize::from(side)][1] = depth;
                    let end =
                        Face { origin: f.start + f.along * f.length, along: -f.normal, normal: f.along, w: depth, h };
                    self.facade(end, mix(module_key, 78), false);
                }
                u += w;
                seg += 1;
            }
        }
    }

    /// In front of a built side: sidewalk and road-surface features, street lamps, signs,
    /// and a traffic light at the corner.
    fn street_furniture(&mut self, s: &BlockSide, rng: &mut SplitMix64) {
        let (cfg, f) = (self.cfg, &s.f);
        self.ground_points(f, [0.0, cfg.sidewalk_width], 0.12, class::SIDEWALK, mix(s.key, 1));
        self.ground_points(f, [cfg.sidewalk_width, cfg.street_half_width()], 0.04, class::ROAD, mix(s.key, 2));
        let kerb = cfg.sidewalk_width - 0.4;
        let mut u = uniform(rng, 3.0, 20.0);
        while u < f.length - 2.0 {
            let at = f.start + f.along * u + f.normal * kerb;
            self.pole(at, 7.0, mix(s.key, mix(3, u.to_bits())));
            self.lamps.push(at);
            u += uniform(rng, 18.0, 30.0);
        }
        let mut u = uniform(rng, 5.0, 30.0);
        while u < f.length - 5.0 {
            let at = f.start + f.along * u + f.normal * (kerb + 0.2);
            let k = mix(s.key, mix(4, u.to_bits()));
            self.pole(at, 2.6, k);
            let sign = Panel { center: at + f.along * 0.1, facing: f.along, half_w: 0.35, z0: 1.9, z1: 2.6 };
            self.panel(sign, class::TRAFFIC_SIGN, 10, mix(k, 1));
            u += uniform(rng, 25.0, 50.0);
        }
        let corner = f.start + f.normal * kerb + f.along * 0.5;
        let k = mix(s.key, 5);
        self.pole(corner, 3.6, k);
        let light = Panel { center: corner - f.along * 0.1, facing: -f.along, half_w: 0.2, z0: 2.6, z1: 3.6 };
        self.panel(light, class::TRAFFIC_LIGHT, 8, mix(k, 1));
    }

    /// A park side: a tree row along the verge and a second, irregular one further in
    /// (both clear of an aliased pavilion), terrain and road-surface features.
    fn park_side(&mut self, s: &BlockSide, rng: &mut SplitMix64) {
        let (cfg, f) = (self.cfg, &s.f);
        let blocked = |u: f64| s.alias_span.is_some_and(|(a0, a1)| u > a0 - 3.0 && u < a1 + 3.0);
        let mut u = uniform(rng, 2.0, 6.0);
        while u < f.length - 2.0 {
            if !blocked(u) {
                self.tree(f.start + f.along * u - f.normal * 2.5, mix(s.key, mix(6, u.to_bits())));
            }
            u += uniform(rng, 7.0, 10.0);
        }
        for k in 0..4u64 {
            let u = uniform(rng, 4.0, f.length - 4.0);
            if !blocked(u) {
                self.tree(f.start + f.along * u - f.normal * uniform(rng, 9.0, 16.0), mix(s.key, mix(7, k)));
            }
        }
        self.ground_points(f, [-8.0, cfg.sidewalk_width], 0.08, class::TERRAIN, mix(s.key, 8));
        self.ground_points(f, [cfg.sidewalk_width, cfg.street_half_width()], 0.04, class::ROAD, mix(s.key, 2));
    }
}

/// One side of a block being built: its frame, index, key and aliased module, if any.
struct BlockSide {
    f: SideFrame,
    side: u8,
    key: u64,
    alias: Option<AliasPlacement>,
    /// `(start, end)` of the aliased module along the side.
    alias_span: Option<(f64, f64)>,
}

/// Generates the world. `sets` is the number of landmark sets (2 + query conditions).
pub fn build_world(cfg: &WorldConfig, seed: u64, route_edges: &[StreetEdge], sets: u8) -> World {
    let mut rng = SplitMix64::new(mix(seed, 0xB10C));
    let mut kinds = BlockKinds::new(cfg);
    let aliases = place_aliases(cfg, route_edges, &mut kinds, &mut rng);
    let blocks: Vec<BlockKind> = kinds
        .kinds
        .into_iter()
        .map(|k| {
            k.unwrap_or_else(|| if rng.next_f64() < cfg.park_fraction { BlockKind::Park } else { BlockKind::Built })
        })
        .collect();

    let mut b = Builder {
        cfg,
        seed,
        prims: Vec::new(),
        dynamic: vec![Vec::new(); usize::from(sets)],
        landmarks: Vec::new(),
        lamps: Vec::new(),
    };
    // `blocks` is row-major from cell (-1, -1), the order of this walk.
    let cells =
        (-1..=cfg.route_blocks_y as i32).flat_map(|bj| (-1..=cfg.route_blocks_x as i32).map(move |bi| (bi, bj)));
    for ((bi, bj), &kind) in cells.zip(&blocks) {
        b.block(bi, bj, kind, &aliases, sets);
    }
    let Builder { prims, dynamic, mut landmarks, lamps, .. } = b;
    mark_lamp_lit(&mut landmarks, &lamps);
    World {
        config: cfg.clone(),
        blocks,
        static_primitives: prims,
        dynamic_primitives: dynamic,
        landmarks,
        aliases,
        route_edges: route_edges.to_vec(),
    }
}

/// The block kinds decided so far, row-major from cell `(-1, -1)` (see [`World::blocks`]).
struct BlockKinds {
    kinds: Vec<Option<BlockKind>>,
    nbx: i32,
}

impl BlockKinds {
    fn new(cfg: &WorldConfig) -> Self {
        let nbx = cfg.route_blocks_x as i32 + 2;
        let nby = cfg.route_blocks_y as i32 + 2;
        Self { kinds: vec![None; (nbx * nby) as usize], nbx }
    }

    fn index(&self, bi: i32, bj: i32) -> usize {
        ((bj + 1) * self.nbx + (bi + 1)) as usize
    }

    fn get(&self, s: &SideRef) -> Option<BlockKind> {
        self.kinds[self.index(s.bi, s.bj)]
    }
}

/// Aliased modules: each group on `alias_copies` route-facing sides of distinct blocks and
/// streets, in different surroundings (see [`AliasSetting`]); the blocks they stand on get
/// the kind their setting needs.
fn place_aliases(
    cfg: &WorldConfig,
    route_edges: &[StreetEdge],
    kinds: &mut BlockKinds,
    rng: &mut SplitMix64,
) -> Vec<AliasPlacement> {
    let mut candidates: Vec<SideRef> = Vec::new();
    for bj in -1..=cfg.route_blocks_y as i32 {
        for bi in -1..=cfg.route_blocks_x as i32 {
            for side in 0..4u8 {
                let s = SideRef { bi, bj, side };
                if route_edges.contains(&side_street(s)) {
                    candidates.push(s);
                }
            }
        }
    }
    rng.shuffle(&mut candidates);
    let alias_w = cfg.alias_size[0];
    let mut aliases: Vec<AliasPlacement> = Vec::new();
    for group in 0..cfg.alias_groups {
        // Copies of one module stand on distinct blocks and distinct streets (never two in
        // one view); a side holds one module. Copy `c` takes setting `(group + c) % 3`,
        // on a block whose kind fits it (any side if no such block is left).
        let mut group_blocks: Vec<(i32, i32)> = Vec::new();
        let mut group_streets = Vec::new();
        for copy in 0..cfg.alias_copies {
            let wanted = AliasSetting::CYCLE[((group + copy) % 3) as usize];
            let free = |s: &SideRef| {
                !aliases.iter().any(|a| a.side == *s)
                    && !group_blocks.contains(&(s.bi, s.bj))
                    && !group_streets.contains(&side_street(*s))
            };
            let strict = candidates.iter().find(|s| free(s) && kinds.get(s).is_none_or(|k| k == wanted.block_kind()));
            let (s, setting) = match strict {
                Some(s) => (*s, wanted),
                None => match candidates.iter().find(|s| free(s)) {
                    Some(s) => {
                        let setting = match kinds.get(s) {
                            Some(BlockKind::Park) => AliasSetting::Pavilion,
                            _ if wanted == AliasSetting::Pavilion => AliasSetting::Row,
                            _ => wanted,
                        };
                        (*s, setting)
                    }
                    None => break,
                },
            };
            group_blocks.push((s.bi, s.bj));
            group_streets.push(side_street(s));
            let kind = setting.block_kind();
            let index = kinds.index(s.bi, s.bj);
            kinds.kinds[index] = Some(kind);
            let f = side_frame(cfg, s);
            // Off-centre, so the neighbours and the cross streets sit elsewhere in the view;
            // on the west and east sides of a built block clear of the corner buildings
            // (at most 16 m deep) of the south and north rows.
            let margin = if kind == BlockKind::Built && s.side >= 2 { 16.5 } else { 4.0 };
            let hi = (f.length - alias_w - margin).max(margin);
            let offset = uniform(rng, margin.min(hi), hi);
            let center = f.start + f.along * (offset + 0.5 * alias_w);
            aliases.push(AliasPlacement { group, side: s, kind, setting, offset, center });
        }
    }
    aliases
}

/// Marks the static landmarks within [`LAMP_LIGHT_RADIUS`] (on the ground) of a lamp as lit.
fn mark_lamp_lit(landmarks: &mut [Landmark], lamps: &[DVec2]) {
    let lamp_marks: Vec<Landmark> = lamps
        .iter()
        .map(|&g| Landmark {
            pos: DVec3::new(g.x, g.y, 0.0),
            normal: DVec3::Z,
            class: class::POLE,
            set: SET_STATIC,
            aliased: false,
            lit: true,
            key: 0,
            range: 0.0,
        })
        .collect();
    let grid = LandmarkGrid::new(&lamp_marks, 8.0);
    for l in landmarks.iter_mut().filter(|l| l.set == SET_STATIC && !l.lit) {
        let g = l.pos.truncate();
        let mut lit = false;
        grid.for_each_near(g, LAMP_LIGHT_RADIUS, |i| {
            lit |= (lamp_marks[i as usize].pos.truncate() - g).length() < LAMP_LIGHT_RADIUS;
        });
        l.lit = lit;
    }
}

/// A uniform 2D grid over landmark positions, for "which landmarks are near here".
pub struct LandmarkGrid {
    origin: DVec2,
    cell: f64,
    nx: i64,
    ny: i64,
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl LandmarkGrid {
    /// Indexes `landmarks` in cells of `cell` metres.
    pub fn new(landmarks: &[Landmark], cell: f64) -> Self {
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        for l in landmarks {
            lo = lo.min(l.pos.truncate());
            hi = hi.max(l.pos.truncate());
        }
        if !lo.is_finite() {
            lo = DVec2::ZERO;
            hi = DVec2::ONE;
        }
        let nx = (((hi.x - lo.x) / cell).floor() as i64 + 1).max(1);
        let ny = (((hi.y - lo.y) / cell).floor() as i64 + 1).max(1);
        let cell_of = |p: DVec2| {
            let cx = (((p.x - lo.x) / cell).floor() as i64).clamp(0, nx - 1);
            let cy = (((p.y - lo.y) / cell).floor() as i64).clamp(0, ny - 1);
            (cy * nx + cx) as usize
        };
        let mut counts = vec![0u32; (nx * ny) as usize + 1];
        for l in landmarks {
            counts[cell_of(l.pos.truncate()) + 1] += 1;
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let starts = counts.clone();
        let mut fill = counts;
        let mut items = vec![0u32; landmarks.len()];
        for (i, l) in landmarks.iter().enumerate() {
            let c = cell_of(l.pos.truncate());
            items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        Self { origin: lo, cell, nx, ny, starts, items }
    }

    /// Calls `f` with every landmark index in the cells overlapping the disc
    /// `(center, radius)`, in increasing cell order (deterministic).
    pub fn for_each_near(&self, center: DVec2, radius: f64, mut f: impl FnMut(u32)) {
        let x0 = (((center.x - radius - self.origin.x) / self.cell).floor() as i64).max(0);
        let x1 = (((center.x + radius - self.origin.x) / self.cell).floor() as i64).min(self.nx - 1);
        let y0 = (((center.y - radius - self.origin.y) / self.cell).floor() as i64).max(0);
        let y1 = (((center.y + radius - self.origin.y) / self.cell).floor() as i64).min(self.ny - 1);
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let c = (cy * self.nx + cx) as usize;
                for &i in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                    f(i);
                }
            }
        }
    }
}
