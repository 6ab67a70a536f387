//! Serialises a [`PackedMap`] through `semloc::map`'s writer.
//!
//! Descriptors held in memory go to [`write_map`] as they are. Spilled descriptors
//! ([`SpilledDescriptors`]) are spliced in: `write_map` writes (and checks) the map with
//! an empty descriptor section and `descriptor_dim` 0, and [`Splicer`] patches that
//! stream on its way out: META's `descriptor_dim`, the section table (the descriptor
//! section's length, count and CRC, the later sections' offsets, META's CRC), the file
//! length and the header CRC, and inserts the spilled bytes where the empty section sits.
//! The result is byte for byte what `write_map` writes from the same descriptors in
//! memory (tested), while memory holds only a 1 MiB copy buffer of them.

use std::io::{self, Write};
use std::mem::offset_of;

use anyhow::{Context, Result, ensure};
use glam::Vec3;
use semloc::map::layout::{
    CameraRecord, HEADER_SIZE, Header, ImageRecord, MapMeta, ObservationRecord, PointRecord, SECTION_ENTRY_SIZE, SectionEntry,
    TABLE_OFFSET, align_up,
};
use semloc::map::{MapContents, SectionKind, WriteSummary, write_map};
use semloc::map::{F32, F64, U32};

use super::descriptors::{DescriptorBytes, SpilledDescriptors};
use super::{PackedMap, StoredDescriptors};

/// Writes `map` (with `provenance` JSON) to `out`. The output depends only on the inputs:
/// the same map gives the same bytes, whether its descriptors are in memory or spilled.
pub fn write_packed<W: Write>(map: &PackedMap, provenance: &str, out: W) -> Result<WriteSummary> {
    let cameras: Vec<CameraRecord> = map.cameras.iter().map(CameraRecord::new).collect();
    let mut names = Vec::new();
    let mut images = Vec::with_capacity(map.images.len());
    for img in &map.images {
        let offset = u32::try_from(names.len()).context("image names exceed 4 GiB")?;
        names.extend_from_slice(img.name.as_bytes());
        let len = u32::try_from(img.name.len()).context("image name too long")?;
        images.push(ImageRecord::new(img.camera, offset, len, img.obs_start, img.obs_count, &img.pose_local));
    }
    let points: Vec<PointRecord> = map
        .points
        .iter()
        .map(|p| PointRecord::new(Vec3::from_array(p.position), Vec3::from_array(p.view_dir), p.d_min, p.d_max, p.theta, p.label))
        .collect();
    let observations: Vec<ObservationRecord> = map.observations.iter().map(|o| ObservationRecord::new(o.xy, o.point)).collect();
    let grid: Vec<U32> = map.grid_cells.iter().map(|&c| U32::new(c)).collect();
    let global: Option<Vec<F32>> = map.global.as_ref().map(|g| g.data.iter().map(|&v| F32::new(v)).collect());
    let pca: Option<(Vec<F32>, Vec<F32>)> = map.global.as_ref().and_then(|g| g.pca.as_ref()).map(|p| {
        (p.mean.iter().map(|&v| F32::new(v)).collect(), p.components.iter().map(|&v| F32::new(v)).collect())
    });

    let mut meta = MapMeta::default();
    meta.origin = map.origin.to_array().map(F64::new);
    meta.descriptor_dim = U32::new(map.descriptor_dim as u32);
    let (kind, scale) = match map.descriptor_kind {
        StoredDescriptors::U8 => (0, 1.0),
        StoredDescriptors::F16 => (1, 1.0),
        StoredDescriptors::I8 { scale } => (2, scale),
    };
    meta.descriptor_kind = U32::new(kind);
    meta.descriptor_scale = F32::new(scale);
    if let Some(g) = &map.global {
        meta.global_dim = U32::new(g.dim as u32);
        meta.global_source_dim = U32::new(g.pca.as_ref().map_or(g.dim, |p| p.source_dim) as u32);
    }
    meta.has_labels = U32::new(map.has_labels as u32);
    meta.theta_floor_rad = F32::new(map.theta_floor);
    let f3 = |v: glam::DVec3| [F32::new(v.x as f32), F32::new(v.y as f32), F32::new(v.z as f32)];
    meta.up = f3(map.grid.up);
    meta.grid_axis_u = f3(map.grid.axis_u);
    meta.grid_axis_v = f3(map.grid.axis_v);
    meta.grid_origin_uv = [F32::new(map.grid.origin_uv[0] as f32), F32::new(map.grid.origin_uv[1] as f32)];
    meta.grid_cell_size = F32::new(map.grid.cell_size as f32);
    meta.grid_nu = U32::new(map.grid.nu);
    meta.grid_nv = U32::new(map.grid.nv);

    let contents = MapContents {
        meta,
        cameras: &cameras,
        images: &images,
        names: &names,
        points: &points,
        observations: &observations,
        descriptors: map.descriptors.in_memory().unwrap_or(&[]),
        global: global.as_deref(),
        pca: pca.as_ref().map(|(m, c)| (m.as_slice(), c.as_slice())),
        grid: &grid,
        provenance: Some(provenance),
        extra_sections: &[],
    };
    match &map.descriptors {
        DescriptorBytes::InMemory(_) => Ok(write_map(out, &contents)?),
        DescriptorBytes::Spilled(spilled) => write_spliced(out, contents, spilled),
    }
}

/// The file length [`write_packed`] will write, to within the section padding (for a
/// progress bar).
pub fn approximate_file_len(map: &PackedMap, provenance: &str) -> u64 {
    let global = map.global.as_ref().map_or(0, |g| g.data.len() + g.pca.as_ref().map_or(0, |p| p.mean.len() + p.components.len()));
    let names: usize = map.images.iter().map(|i| i.name.len()).sum();
    let records = map.cameras.len() * size_of::<CameraRecord>()
        + map.images.len() * size_of::<ImageRecord>()
        + map.points.len() * size_of::<PointRecord>()
        + map.observations.len() * size_of::<ObservationRecord>()
        + (global + map.grid_cells.len()) * 4
        + names
        + provenance.len()
        + size_of::<MapMeta>()
        + HEADER_SIZE
        + 12 * (SECTION_ENTRY_SIZE + 64);
    records as u64 + map.descriptors.len()
}

fn write_spliced<W: Write>(out: W, contents: MapContents<'_>, spilled: &SpilledDescriptors) -> Result<WriteSummary> {
    let kind = contents.meta.descriptor_kind().context("unknown descriptor kind")?;
    let expected = (contents.observations.len() as u64)
        .checked_mul(u64::from(contents.meta.descriptor_dim.get()))
        .and_then(|n| n.checked_mul(kind.element_size() as u64))
        .context("descriptor section size overflows")?;
    ensure!(
        spilled.len == expected,
        "the spilled descriptors hold {} bytes, {} observations x {} dims need {expected}",
        spilled.len,
        contents.observations.len(),
        contents.meta.descriptor_dim.get()
    );
    let shift = align_up(spilled.len).context("descriptor section too large")?;
    let mut without = contents;
    without.meta.descriptor_dim = U32::new(0);
    without.descriptors = &[];
    let mut splicer = Splicer {
        out,
        spilled,
        descriptor_dim: contents.meta.descriptor_dim.get(),
        shift,
        prefix: Some(Vec::new()),
        descriptor_offset: 0,
        position: 0,
        injected: false,
    };
    let mut summary = write_map(&mut splicer, &without)?;
    splicer.finish()?;
    let at = summary.sections.iter().position(|s| s.kind == SectionKind::DESCRIPTORS).context("no descriptor section written")?;
    summary.sections[at].bytes = spilled.len;
    for later in &mut summary.sections[at + 1..] {
        later.offset += shift;
    }
    summary.total_bytes += shift;
    Ok(summary)
}

fn get_u32(bytes: &[u8], at: usize) -> io::Result<u32> {
    bytes.get(at..at + 4).and_then(|b| b.try_into().ok()).map(u32::from_le_bytes).ok_or_else(|| io::Error::other("map prefix too short"))
}

fn get_u64(bytes: &[u8], at: usize) -> io::Result<u64> {
    bytes.get(at..at + 8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes).ok_or_else(|| io::Error::other("map prefix too short"))
}

fn put(bytes: &mut [u8], at: usize, value: &[u8]) -> io::Result<()> {
    bytes.get_mut(at..at + value.len()).ok_or_else(|| io::Error::other("map prefix too short"))?.copy_from_slice(value);
    Ok(())
}

/// The `io::Write` between `write_map` (writing a map with an empty descriptor section)
/// and the output; see the module documentation. Positions are in the stream
/// `write_map` writes.
struct Splicer<'a, W: Write> {
    out: W,
    spilled: &'a SpilledDescriptors,
    /// The real `descriptor_dim`.
    descriptor_dim: u32,
    /// How much later the sections after the descriptors start: the spilled length
    /// rounded up to the section alignment.
    shift: u64,
    /// Header, table and META, collected until complete, then patched and written.
    prefix: Option<Vec<u8>>,
    /// Where the (empty) descriptor section starts.
    descriptor_offset: u64,
    /// Bytes received from `write_map` so far.
    position: u64,
    /// Whether the spilled bytes are written.
    injected: bool,
}

impl<W: Write> Splicer<'_, W> {
    /// Patches and writes the prefix once it holds header, table and META; returns the
    /// bytes it held past META, to be passed on.
    fn try_flush_prefix(&mut self) -> io::Result<Option<Vec<u8>>> {
        let Some(prefix) = self.prefix.as_mut() else { return Ok(None) };
        if prefix.len() < HEADER_SIZE {
            return Ok(None);
        }
        let sections = get_u32(prefix, offset_of!(Header, section_count))? as usize;
        let table_end = TABLE_OFFSET + sections * SECTION_ENTRY_SIZE;
        if prefix.len() < table_end {
            return Ok(None);
        }
        let entry = |i: usize, field: usize| TABLE_OFFSET + i * SECTION_ENTRY_SIZE + field;
        let find = |prefix: &[u8], kind: SectionKind| -> io::Result<usize> {
            (0..sections)
                .find(|&i| get_u32(prefix, entry(i, offset_of!(SectionEntry, kind))).ok() == Some(kind.0))
                .ok_or_else(|| io::Error::other(format!("the map has no {kind} section")))
        };
        let meta = find(prefix, SectionKind::META)?;
        let meta_offset = get_u64(prefix, entry(meta, offset_of!(SectionEntry, offset)))? as usize;
        let meta_len = get_u64(prefix, entry(meta, offset_of!(SectionEntry, length)))? as usize;
        let meta_end = meta_offset + meta_len;
        if prefix.len() < meta_end {
            return Ok(None);
        }
        let descriptors = find(prefix, SectionKind::DESCRIPTORS)?;
        if descriptors <= meta {
            return Err(io::Error::other("the descriptor section precedes META"));
        }
        let mut prefix = self.prefix.take().unwrap_or_default();
        let rest = prefix.split_off(meta_end);

        put(&mut prefix, meta_offset + offset_of!(MapMeta, descriptor_dim), &self.descriptor_dim.to_le_bytes())?;
        let meta_crc = crc32fast::hash(&prefix[meta_offset..meta_end]);
        put(&mut prefix, entry(meta, offset_of!(SectionEntry, crc32)), &meta_crc.to_le_bytes())?;

        self.descriptor_offset = get_u64(&prefix, entry(descriptors, offset_of!(SectionEntry, offset)))?;
        let elem = u64::from(get_u32(&prefix, entry(descriptors, offset_of!(SectionEntry, elem_size)))?.max(1));
        put(&mut prefix, entry(descriptors, offset_of!(SectionEntry, length)), &self.spilled.len.to_le_bytes())?;
        put(&mut prefix, entry(descriptors, offset_of!(SectionEntry, count)), &(self.spilled.len / elem).to_le_bytes())?;
        put(&mut prefix, entry(descriptors, offset_of!(SectionEntry, crc32)), &self.spilled.crc32.to_le_bytes())?;
        for later in descriptors + 1..sections {
            let at = entry(later, offset_of!(SectionEntry, offset));
            let moved = get_u64(&prefix, at)? + self.shift;
            put(&mut prefix, at, &moved.to_le_bytes())?;
        }
        let file_len = get_u64(&prefix, offset_of!(Header, file_len))? + self.shift;
        put(&mut prefix, offset_of!(Header, file_len), &file_len.to_le_bytes())?;

        // The header CRC as the reader computes it: the header with the CRC field zeroed,
        // then the table.
        let crc_at = offset_of!(Header, header_crc32);
        put(&mut prefix, crc_at, &[0; 4])?;
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&prefix[..table_end]);
        put(&mut prefix, crc_at, &hasher.finalize().to_le_bytes())?;

        self.out.write_all(&prefix)?;
        self.position = meta_end as u64;
        Ok(Some(rest))
    }

    fn inject(&mut self) -> io::Result<()> {
        self.spilled.copy_to(&mut self.out).map_err(io::Error::other)?;
        let padding = self.shift - self.spilled.len;
        self.out.write_all(&vec![0u8; padding as usize])?;
        self.injected = true;
        Ok(())
    }

    /// Passes `bytes` (at `self.position` of the `write_map` stream) on, inserting the
    /// spilled descriptors at the descriptor section's offset.
    fn pass_on(&mut self, bytes: &[u8]) -> io::Result<()> {
        if !self.injected {
            let before = usize::try_from(self.descriptor_offset.saturating_sub(self.position)).unwrap_or(usize::MAX);
            if before < bytes.len() {
                self.out.write_all(&bytes[..before])?;
                self.inject()?;
                self.out.write_all(&bytes[before..])?;
                self.position += bytes.len() as u64;
                return Ok(());
            }
        }
        self.out.write_all(bytes)?;
        self.position += bytes.len() as u64;
        Ok(())
    }

    fn finish(mut self) -> Result<()> {
        ensure!(self.prefix.is_none(), "the map ended inside its header");
        if !self.injected {
            ensure!(self.position == self.descriptor_offset, "the map ended before its descriptor section");
            self.inject()?;
        }
        self.out.flush()?;
        Ok(())
    }
}

impl<W: Write> Write for Splicer<'_, W> {
    fn write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        match self.prefix.as_mut() {
            Some(prefix) => {
                prefix.extend_from_slice(bytes);
                if let Some(rest) = self.try_flush_prefix()? {
                    self.pass_on(&rest)?;
                }
            }
            None => self.pass_on(bytes)?,
        }
        Ok(bytes.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}
