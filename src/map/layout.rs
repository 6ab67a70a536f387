//! Every byte of the packed map format v1, in one place.
//!
//! All multi-byte values are little-endian and every record is built from zerocopy's
//! little-endian wrappers, so records have alignment 1: a record can be viewed in place
//! from any byte slice, whatever its address. Sections still start on 64-byte boundaries
//! in the file (cache lines, SIMD loads of descriptor rows).
//!
//! Reserved fields are explicit (zerocopy's `IntoBytes` refuses hidden padding); the
//! writer fills them with zeros. `docs/map-format.md` describes the same layout in
//! tables; `tests/map_format.rs` checks that the two agree.

use glam::{DVec3, Vec3};
use zerocopy::byteorder::little_endian::{F32, F64, U16, U32, U64};
use zerocopy::{FromBytes, FromZeros, Immutable, IntoBytes, KnownLayout, Unaligned};

use crate::geometry::camera::MAX_CAMERA_PARAMS;
use crate::geometry::{Camera, CameraError, CameraModelId, Pose};

/// The first eight bytes of every map file.
pub const MAGIC: [u8; 8] = *b"SEMLOCMP";
/// The major version this build reads and writes. A file with another major is refused.
pub const VERSION_MAJOR: u16 = 1;
/// The minor version this build writes. Minor versions only add optional sections, so a
/// reader accepts any minor of its major. 1.1 added IMAGE_INDEX and GEO_REGISTRATION;
/// 1.2 added DESCRIPTOR_PROJECTION, the [`DESCRIPTORS_PROJECTED`] flag and the i4 and i2
/// kinds.
pub const VERSION_MINOR: u16 = 2;

/// Set in `MapMeta::descriptor_kind` when DESCRIPTORS holds projected codes (format 1.2):
/// DESCRIPTOR_PROJECTION is then required, and a reader that does not know the flag sees
/// an unknown descriptor kind and refuses the map instead of matching raw query
/// descriptors against codes.
pub const DESCRIPTORS_PROJECTED: u32 = 0x100;

/// Size in bytes of [`Header`].
pub const HEADER_SIZE: usize = 64;
/// Size in bytes of one [`SectionEntry`]; the section table follows the header directly.
pub const SECTION_ENTRY_SIZE: usize = 40;
/// Size in bytes of [`MapMeta`].
pub const META_SIZE: usize = 256;
/// Size in bytes of [`CameraRecord`].
pub const CAMERA_RECORD_SIZE: usize = 144;
/// Size in bytes of [`ImageRecord`].
pub const IMAGE_RECORD_SIZE: usize = 88;
/// Size in bytes of [`PointRecord`].
pub const POINT_RECORD_SIZE: usize = 40;
/// Size in bytes of [`GeoRecord`].
pub const GEO_RECORD_SIZE: usize = 128;
/// Size in bytes of [`ProjectionHeader`].
pub const PROJECTION_HEADER_SIZE: usize = 64;
/// Size in bytes of [`ObservationRecord`].
pub const OBSERVATION_RECORD_SIZE: usize = 12;
/// Every section starts at a multiple of this many bytes; the gaps are zero.
pub const SECTION_ALIGN: usize = 64;
/// Most sections a file may list. Bounds the work `Map::from_bytes` does on the table, so
/// opening stays O(1) in the map size whatever the header claims.
pub const MAX_SECTIONS: usize = 64;
/// Byte offset of the section table.
pub const TABLE_OFFSET: usize = HEADER_SIZE;

/// Point label meaning "no label" (Cityscapes' ignore trainId).
pub const NO_LABEL: u8 = 255;
/// Point labels are Cityscapes trainIds `0..NUM_LABELS` (or [`NO_LABEL`]): the label space
/// of the format, which `semantics::classes` names.
pub const NUM_LABELS: usize = 19;

/// A section kind, as stored in the section table. The named constants are the kinds of
/// format v1; any other value is a section a later minor version added, which readers
/// skip.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SectionKind(pub u32);

impl SectionKind {
    /// One [`MapMeta`] record. Required.
    pub const META: SectionKind = SectionKind(1);
    /// [`CameraRecord`]s. Required.
    pub const CAMERAS: SectionKind = SectionKind(2);
    /// [`ImageRecord`]s. Required.
    pub const IMAGES: SectionKind = SectionKind(3);
    /// UTF-8 bytes of all image names, addressed by `ImageRecord::name_offset/len`. Required.
    pub const NAMES: SectionKind = SectionKind(4);
    /// [`PointRecord`]s, sorted by grid cell. Required.
    pub const POINTS: SectionKind = SectionKind(5);
    /// [`ObservationRecord`]s grouped by image. Required.
    pub const OBSERVATIONS: SectionKind = SectionKind(6);
    /// Local descriptors, one row of `descriptor_dim` scalars per observation, same order
    /// as OBSERVATIONS. Required.
    pub const DESCRIPTORS: SectionKind = SectionKind(7);
    /// Global descriptors `[F32]`, images x `global_dim`, row-major. Optional (present when
    /// `global_dim > 0`).
    pub const GLOBAL: SectionKind = SectionKind(8);
    /// PCA of the global descriptors `[F32]`: mean (`global_source_dim`), then components
    /// (`global_dim` x `global_source_dim`, row-major). Optional (required when
    /// `global_source_dim != global_dim`).
    pub const PCA: SectionKind = SectionKind(9);
    /// `[U32]` of `grid_nu * grid_nv + 1` prefix offsets into POINTS. Required.
    pub const GRID: SectionKind = SectionKind(10);
    /// UTF-8 JSON: tool version, input hashes, options. Optional.
    pub const PROVENANCE: SectionKind = SectionKind(11);
    /// `[U32]`: the database images by the grid cell of their camera centre, for priors
    /// (format 1.1): `grid_nu * grid_nv + 1` prefix offsets, then `num_images` image
    /// indices sorted by cell. Optional; the writer derives it from IMAGES and the grid.
    pub const IMAGE_INDEX: SectionKind = SectionKind(12);
    /// One [`GeoRecord`]: how the map frame relates to a geographic frame (format 1.1).
    /// Optional.
    pub const GEO_REGISTRATION: SectionKind = SectionKind(13);
    /// Compressed local descriptors (format 1.2): a [`ProjectionHeader`], then the
    /// projection's mean (`source_dim` f32) and components (`descriptor_dim x source_dim`
    /// f32, row-major). DESCRIPTORS then holds the codes `round(W (x - mean) / scale)`
    /// (i8; i4 at `scale = 16 descriptor_scale`; i2 codes `c` for `32 (2c - 3)` int8 units),
    /// and queries give descriptors in the
    /// source encoding, which the runtime projects to int8 at `descriptor_scale`.
    /// Required exactly when `descriptor_kind` has [`DESCRIPTORS_PROJECTED`] (bytes,
    /// element size 1).
    pub const DESCRIPTOR_PROJECTION: SectionKind = SectionKind(14);

    /// The sections every v1 file must have.
    pub const REQUIRED: [SectionKind; 8] = [
        Self::META,
        Self::CAMERAS,
        Self::IMAGES,
        Self::NAMES,
        Self::POINTS,
        Self::OBSERVATIONS,
        Self::DESCRIPTORS,
        Self::GRID,
    ];

    /// All kinds of format v1 (every minor this build knows), in kind order.
    pub const ALL_V1: [SectionKind; 14] = [
        Self::META,
        Self::CAMERAS,
        Self::IMAGES,
        Self::NAMES,
        Self::POINTS,
        Self::OBSERVATIONS,
        Self::DESCRIPTORS,
        Self::GLOBAL,
        Self::PCA,
        Self::GRID,
        Self::PROVENANCE,
        Self::IMAGE_INDEX,
        Self::GEO_REGISTRATION,
        Self::DESCRIPTOR_PROJECTION,
    ];

    /// The section's name (`"UNKNOWN"` for kinds this build does not know).
    pub fn name(self) -> &'static str {
        match self {
            Self::META => "META",
            Self::CAMERAS => "CAMERAS",
            Self::IMAGES => "IMAGES",
            Self::NAMES => "NAMES",
            Self::POINTS => "POINTS",
            Self::OBSERVATIONS => "OBSERVATIONS",
            Self::DESCRIPTORS => "DESCRIPTORS",
            Self::GLOBAL => "GLOBAL",
            Self::PCA => "PCA",
            Self::GRID => "GRID",
            Self::PROVENANCE => "PROVENANCE",
            Self::IMAGE_INDEX => "IMAGE_INDEX",
            Self::GEO_REGISTRATION => "GEO_REGISTRATION",
            Self::DESCRIPTOR_PROJECTION => "DESCRIPTOR_PROJECTION",
            _ => "UNKNOWN",
        }
    }

    /// Whether this build knows the kind.
    pub fn is_known(self) -> bool {
        Self::ALL_V1.contains(&self)
    }

    /// The element size (bytes) the table must give for a known kind: the record size,
    /// or the scalar size for array sections. `None` for DESCRIPTORS (it depends on
    /// `descriptor_kind`) and for unknown kinds.
    pub fn fixed_elem_size(self) -> Option<u32> {
        let size = match self {
            Self::META => META_SIZE,
            Self::CAMERAS => CAMERA_RECORD_SIZE,
            Self::IMAGES => IMAGE_RECORD_SIZE,
            Self::POINTS => POINT_RECORD_SIZE,
            Self::OBSERVATIONS => OBSERVATION_RECORD_SIZE,
            Self::NAMES | Self::PROVENANCE | Self::DESCRIPTOR_PROJECTION => 1,
            Self::GLOBAL | Self::PCA | Self::GRID | Self::IMAGE_INDEX => 4,
            Self::GEO_REGISTRATION => GEO_RECORD_SIZE,
            _ => return None,
        };
        // Every size above is a small constant.
        Some(size as u32)
    }
}

impl std::fmt::Display for SectionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (kind {})", self.name(), self.0)
    }
}

/// The file header at byte 0.
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct Header {
    /// [`MAGIC`].
    pub magic: [u8; 8],
    /// [`VERSION_MAJOR`] of the writer.
    pub version_major: U16,
    /// [`VERSION_MINOR`] of the writer.
    pub version_minor: U16,
    /// Number of [`SectionEntry`]s following the header (at most [`MAX_SECTIONS`]).
    pub section_count: U32,
    /// Length of the whole file in bytes.
    pub file_len: U64,
    /// CRC-32 (IEEE, `crc32fast`) of the header with this field set to zero, followed by
    /// the section table.
    pub header_crc32: U32,
    /// Zero.
    pub reserved: [u8; 36],
}

/// One entry of the section table.
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct SectionEntry {
    /// [`SectionKind`] value.
    pub kind: U32,
    /// Zero.
    pub reserved: U32,
    /// Byte offset of the section from the start of the file (a multiple of
    /// [`SECTION_ALIGN`]).
    pub offset: U64,
    /// Length of the section in bytes (`count * elem_size`).
    pub length: U64,
    /// Number of elements.
    pub count: U64,
    /// Size of one element in bytes.
    pub elem_size: U32,
    /// CRC-32 (IEEE) of the section's `length` bytes.
    pub crc32: U32,
}

impl SectionEntry {
    /// The entry's kind.
    pub fn kind(&self) -> SectionKind {
        SectionKind(self.kind.get())
    }
}

/// How local descriptors are stored (`MapMeta::descriptor_kind`): the matcher's own
/// enum, whose codes are the on-disk codes.
pub use crate::matching::DescriptorKind;

/// The META section: one record describing the whole map.
///
/// Frames: every position and pose in the file is in the map's LOCAL frame;
/// `X_world = origin + X_local`. Keeping the local frame near the data lets city-scale
/// maps store points in `f32` with millimetre precision.
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct MapMeta {
    /// World coordinates of the local frame's origin, map units.
    pub origin: [F64; 3],
    /// Number of CAMERAS records.
    pub num_cameras: U64,
    /// Number of IMAGES records.
    pub num_images: U64,
    /// Number of POINTS records.
    pub num_points: U64,
    /// Number of OBSERVATIONS records.
    pub num_observations: U64,
    /// Dimensions of a local descriptor.
    pub descriptor_dim: U32,
    /// [`DescriptorKind`] code: 0 = u8, 1 = f16 (LE u16 bits), 2 = i8, 3 = i4 (two per
    /// byte), 4 = i2 (four per byte); with [`DESCRIPTORS_PROJECTED`] added for projected
    /// codes (format 1.2).
    pub descriptor_kind: U32,
    /// Dequantisation scale for i8 descriptors (for i4 and i2, of the int8 value a code
    /// stands for); 1.0 otherwise.
    pub descriptor_scale: F32,
    /// Dimensions of a stored global descriptor (0 = no global descriptors).
    pub global_dim: U32,
    /// Dimensions of the global descriptor before PCA (equals `global_dim` without PCA).
    pub global_source_dim: U32,
    /// 1 when points carry semantic labels, 0 otherwise.
    pub has_labels: U32,
    /// Lower bound on a point's visibility angle `theta`, radians.
    pub theta_floor_rad: F32,
    /// The largest `d_max` of any point, map units (bounds spatial queries).
    pub max_d_max: F32,
    /// Unit "up" vector of the ground plane, local frame.
    pub up: [F32; 3],
    /// Unit first axis of the ground-plane grid (orthogonal to `up`), local frame.
    pub grid_axis_u: [F32; 3],
    /// Unit second axis of the ground-plane grid (orthogonal to `up`), local frame.
    pub grid_axis_v: [F32; 3],
    /// Plane coordinates `(u, v)` of the grid's corner: `u = dot(X_local, grid_axis_u)`.
    pub grid_origin_uv: [F32; 2],
    /// Side of a square grid cell, map units.
    pub grid_cell_size: F32,
    /// Number of cells along `grid_axis_u`.
    pub grid_nu: U32,
    /// Number of cells along `grid_axis_v`.
    pub grid_nv: U32,
    /// Zero in v1.0. Readers of v1 do not interpret these bytes.
    pub reserved: [u8; 112],
}

impl Default for MapMeta {
    /// All zero except `descriptor_scale = 1.0`.
    fn default() -> Self {
        let mut meta = Self::new_zeroed();
        meta.descriptor_scale = F32::new(1.0);
        meta
    }
}

impl MapMeta {
    /// World coordinates of the local frame's origin.
    pub fn origin(&self) -> DVec3 {
        DVec3::new(self.origin[0].get(), self.origin[1].get(), self.origin[2].get())
    }

    /// A world-to-camera pose given in the map's local frame (`X_local = X_world - origin`)
    /// as a world-to-camera pose in the world frame.
    pub fn pose_to_world(&self, local: &Pose) -> Pose {
        // x_cam = R (X - o) + t_l = R X + (t_l - R o)
        let origin = self.origin();
        Pose::new(local.rotation, local.translation - local.rotation * origin)
    }

    /// The descriptor storage kind, `None` for an unknown code.
    pub fn descriptor_kind(&self) -> Option<DescriptorKind> {
        DescriptorKind::from_code(self.descriptor_kind.get() & !DESCRIPTORS_PROJECTED)
    }

    /// DESCRIPTORS holds projected codes ([`DESCRIPTORS_PROJECTED`]).
    pub fn descriptors_projected(&self) -> bool {
        self.descriptor_kind.get() & DESCRIPTORS_PROJECTED != 0
    }

    /// Number of grid cells (`grid_nu * grid_nv`), `None` on overflow.
    pub fn grid_cell_count(&self) -> Option<usize> {
        usize::try_from(self.grid_nu.get()).ok()?.checked_mul(usize::try_from(self.grid_nv.get()).ok()?)
    }

    /// The grid's two axes, `[grid_axis_u, grid_axis_v]`: unit vectors in the ground plane,
    /// local frame.
    pub fn grid_axes(&self) -> [Vec3; 2] {
        [vec3(self.grid_axis_u), vec3(self.grid_axis_v)]
    }

    /// The grid cell index (`iv * grid_nu + iu`) holding a local-frame position. Positions
    /// outside the grid are clamped to the border cells, so every point has a cell.
    /// `None` when the grid is empty or its cell size is not positive and finite.
    pub fn grid_cell_of(&self, local: Vec3) -> Option<usize> {
        let (nu, nv) = (self.grid_nu.get(), self.grid_nv.get());
        let size = self.grid_cell_size.get();
        if nu == 0 || nv == 0 || !(size > 0.0 && size.is_finite()) {
            return None;
        }
        let [axis_u, axis_v] = self.grid_axes();
        let u = (local.dot(axis_u) - self.grid_origin_uv[0].get()) / size;
        let v = (local.dot(axis_v) - self.grid_origin_uv[1].get()) / size;
        let iu = clamp_cell(u, nu);
        let iv = clamp_cell(v, nv);
        usize::try_from(u64::from(iv) * u64::from(nu) + u64::from(iu)).ok()
    }
}

/// `floor(x)` clamped to `[0, n)`; NaN goes to 0. `n > 0`.
fn clamp_cell(x: f32, n: u32) -> u32 {
    if x.is_nan() || x < 0.0 {
        return 0;
    }
    // Float-to-int `as` saturates, and the value is clamped right after.
    (x.floor() as u32).min(n - 1)
}

fn vec3(v: [F32; 3]) -> Vec3 {
    Vec3::new(v[0].get(), v[1].get(), v[2].get())
}

fn f32x3(v: Vec3) -> [F32; 3] {
    [F32::new(v.x), F32::new(v.y), F32::new(v.z)]
}

/// A camera (intrinsics) of the CAMERAS section.
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct CameraRecord {
    /// COLMAP camera model id.
    pub model: U32,
    /// Image width, pixels.
    pub width: U32,
    /// Image height, pixels.
    pub height: U32,
    /// Zero.
    pub reserved: U32,
    /// Parameters in COLMAP order; entries past the model's count are zero.
    pub params: [F64; 16],
}

impl CameraRecord {
    /// The record of a camera.
    pub fn new(camera: &Camera) -> Self {
        let mut record = Self::new_zeroed();
        record.model = U32::new(camera.model as u32);
        record.width = U32::new(camera.width);
        record.height = U32::new(camera.height);
        for (dst, src) in record.params.iter_mut().zip(camera.params.iter()) {
            *dst = F64::new(*src);
        }
        record
    }

    /// The camera, checked by [`Camera::new`].
    pub fn to_camera(&self) -> Result<Camera, CameraError> {
        let id = self.model.get();
        let model = CameraModelId::from_id(i64::from(id)).ok_or(CameraError::UnknownModelId(i64::from(id)))?;
        let mut params = [0.0; MAX_CAMERA_PARAMS];
        for (dst, src) in params.iter_mut().zip(self.params.iter()) {
            *dst = src.get();
        }
        // num_params() <= MAX_CAMERA_PARAMS for every model; `get` keeps that unchecked
        // invariant from ever becoming a panic.
        let used = params.get(..model.num_params()).ok_or(CameraError::Invalid("parameter count"))?;
        Camera::new(model, self.width.get(), self.height.get(), used)
    }
}

/// A registered image of the IMAGES section.
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct ImageRecord {
    /// Index into CAMERAS.
    pub camera: U32,
    /// Byte offset of the image's name in NAMES.
    pub name_offset: U32,
    /// Byte length of the name.
    pub name_len: U32,
    /// Zero.
    pub reserved: U32,
    /// Index of the image's first observation in OBSERVATIONS (and first descriptor row).
    pub obs_start: U64,
    /// Number of observations of the image.
    pub obs_count: U32,
    /// Zero.
    pub reserved2: U32,
    /// Rotation world -> camera, unit quaternion `[w, x, y, z]`, LOCAL frame.
    pub rotation_wxyz: [F64; 4],
    /// Translation world -> camera, LOCAL frame: `x_cam = R * X_local + t`.
    pub translation: [F64; 3],
}

impl ImageRecord {
    /// A record with a local-frame pose and the given name and observation ranges.
    pub fn new(
        camera: u32,
        name_offset: u32,
        name_len: u32,
        obs_start: u64,
        obs_count: u32,
        pose_local: &Pose,
    ) -> Self {
        let mut record = Self::new_zeroed();
        record.camera = U32::new(camera);
        record.name_offset = U32::new(name_offset);
        record.name_len = U32::new(name_len);
        record.obs_start = U64::new(obs_start);
        record.obs_count = U32::new(obs_count);
        let q = pose_local.rotation;
        record.rotation_wxyz = [F64::new(q.w), F64::new(q.x), F64::new(q.y), F64::new(q.z)];
        let t = pose_local.translation;
        record.translation = [F64::new(t.x), F64::new(t.y), F64::new(t.z)];
        record
    }

    /// The pose world -> camera in the LOCAL frame (`x_cam = R * X_local + t`). `None`
    /// when the stored quaternion is zero or a value is not finite.
    pub fn pose(&self) -> Option<Pose> {
        let q = self.rotation_wxyz.map(|v| v.get());
        let t = self.translation.map(|v| v.get());
        Pose::from_wxyz_t(q, t)
    }
}

/// A 3D point of the POINTS section, with its visibility statistics (the paper's Eq. 1).
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct PointRecord {
    /// Position, LOCAL frame, map units.
    pub position: [F32; 3],
    /// Unit mean viewing direction `v_m` (from the point towards the cameras), local frame.
    pub view_dir: [F32; 3],
    /// Smallest distance at which the point was observed, map units.
    pub d_min: F32,
    /// Largest distance at which the point was observed, map units.
    pub d_max: F32,
    /// Eq. (1) angle: between the two extreme viewing directions, radians (floored at
    /// `MapMeta::theta_floor_rad`); the point is visible when `angle(C - X, view_dir) < theta`.
    pub theta: F32,
    /// Cityscapes trainId, [`NO_LABEL`] (255) for none.
    pub label: u8,
    /// Zero.
    pub reserved: [u8; 3],
}

impl PointRecord {
    /// A record from its parts (local frame, map units, radians).
    pub fn new(position: Vec3, view_dir: Vec3, d_min: f32, d_max: f32, theta: f32, label: u8) -> Self {
        Self {
            position: f32x3(position),
            view_dir: f32x3(view_dir),
            d_min: F32::new(d_min),
            d_max: F32::new(d_max),
            theta: F32::new(theta),
            label,
            reserved: [0; 3],
        }
    }

    /// Position, LOCAL frame.
    pub fn position(&self) -> Vec3 {
        vec3(self.position)
    }

    /// Mean viewing direction, LOCAL frame.
    pub fn view_dir(&self) -> Vec3 {
        vec3(self.view_dir)
    }
}

/// A 2D observation of a point in an image (OBSERVATIONS section).
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct ObservationRecord {
    /// Keypoint position, pixels, COLMAP convention (top-left pixel centre at (0.5, 0.5)).
    pub xy: [F32; 2],
    /// Index into POINTS.
    pub point: U32,
}

impl ObservationRecord {
    /// A record from a pixel position and a point index.
    pub fn new(xy: [f32; 2], point: u32) -> Self {
        Self { xy: [F32::new(xy[0]), F32::new(xy[1])], point: U32::new(point) }
    }
}

/// Rounds `offset` up to the next multiple of [`SECTION_ALIGN`]; `None` on overflow.
pub fn align_up(offset: u64) -> Option<u64> {
    // SECTION_ALIGN is a small power of two.
    let align = SECTION_ALIGN as u64;
    offset.checked_add(align - 1).map(|v| v & !(align - 1))
}

// The sizes above are part of the format: a change here that is not a new major
// version is a bug, so it fails the build rather than a test.
const _: () = {
    assert!(size_of::<Header>() == HEADER_SIZE);
    assert!(size_of::<SectionEntry>() == SECTION_ENTRY_SIZE);
    assert!(size_of::<MapMeta>() == META_SIZE);
    assert!(size_of::<CameraRecord>() == CAMERA_RECORD_SIZE);
    assert!(size_of::<ImageRecord>() == IMAGE_RECORD_SIZE);
    assert!(size_of::<PointRecord>() == POINT_RECORD_SIZE);
    assert!(size_of::<ObservationRecord>() == OBSERVATION_RECORD_SIZE);
    assert!(size_of::<GeoRecord>() == GEO_RECORD_SIZE);
    assert!(size_of::<ProjectionHeader>() == PROJECTION_HEADER_SIZE);
    assert!(SECTION_ALIGN.is_power_of_two());
    assert!(HEADER_SIZE + MAX_SECTIONS * SECTION_ENTRY_SIZE <= u32::MAX as usize);
    assert!(MAX_CAMERA_PARAMS == 16);
};

/// [`GeoRecord::frame`]: a local East-North-Up frame tangent to the WGS84 ellipsoid at
/// `origin` (latitude, longitude in degrees, ellipsoidal height in metres).
pub const GEO_FRAME_ENU: u32 = 1;
/// [`GeoRecord::frame`]: UTM (WGS84) in `utm_zone`, easting, northing and ellipsoidal
/// height in metres (`origin` unused, zero).
pub const GEO_FRAME_UTM: u32 = 2;

/// The map's geo-registration (GEO_REGISTRATION): a similarity from a local metric
/// geographic frame `G` (ENU at an origin, or UTM) to the map's world frame,
/// `X_world = scale * R * X_G + translation`.
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct GeoRecord {
    /// [`GEO_FRAME_ENU`] or [`GEO_FRAME_UTM`].
    pub frame: U32,
    /// UTM zone, 1-60 (UTM only, else 0).
    pub utm_zone: U32,
    /// 1 for the southern hemisphere (UTM only, else 0).
    pub utm_south: U32,
    /// Zero.
    pub reserved: U32,
    /// ENU origin: latitude and longitude (degrees, WGS84) and ellipsoidal height (m).
    pub origin: [F64; 3],
    /// Scale from metres to map units.
    pub scale: F64,
    /// Rotation `R`, unit quaternion `[w, x, y, z]`.
    pub rotation_wxyz: [F64; 4],
    /// Translation, map units, world frame.
    pub translation: [F64; 3],
    /// Zero.
    pub reserved2: [u8; 24],
}

/// The header of DESCRIPTOR_PROJECTION: what the query descriptors are before the runtime
/// projects them into the stored code.
#[derive(Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned)]
#[repr(C)]
pub struct ProjectionHeader {
    /// [`DescriptorKind`] code of the source descriptors (the queries'): 0 = u8, 1 = f16.
    pub source_kind: U32,
    /// Their dimension.
    pub source_dim: U32,
    /// Zero.
    pub reserved: [u8; 56],
}

impl ProjectionHeader {
    /// The header of descriptors compressed from `source_dim` values of `source_kind`.
    pub fn new(source_kind: DescriptorKind, source_dim: u32) -> Self {
        let mut header = Self::new_zeroed();
        header.source_kind = U32::new(source_kind.code());
        header.source_dim = U32::new(source_dim);
        header
    }
}
