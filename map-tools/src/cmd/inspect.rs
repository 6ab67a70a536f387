//! `map-tools inspect MAP [--json]`: counts, label histogram, bytes per section and
//! checksum status of a map file. Verifies the whole file by default; the exit code is
//! non-zero when the map cannot be opened or does not verify (the report is still printed).

use std::path::PathBuf;
use std::process::ExitCode;

use semloc::map::{Map, SectionReport};
use semloc::semantics::classes::class_name;
use serde_json::json;

/// Arguments of `map-tools inspect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The map file (written by `map-tools pack`).
    pub map: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Skip the full verification (CRCs of every section, deep structure); only the
    /// O(1) open checks run.
    #[arg(long)]
    pub no_verify: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let map = match Map::open(&args.map) {
        Ok(map) => map,
        Err(err) if args.json => {
            let report = json!({
                "path": args.map.display().to_string(),
                "error": format!("{:#}", anyhow::Error::new(err)),
                "checksums_ok": false,
            });
            println!("{report}");
            return Ok(ExitCode::FAILURE);
        }
        Err(err) => return Err(anyhow::Error::new(err).context(format!("cannot open map {}", args.map.display()))),
    };
    let sections = if args.no_verify { Vec::new() } else { map.section_report() };
    let verdict = if args.no_verify { None } else { Some(map.verify()) };
    let ok = verdict.as_ref().is_none_or(|v| v.is_ok());
    let error = verdict.and_then(|v| v.err()).map(|e| format!("{:#}", anyhow::Error::new(e)));

    let summary = Summary::of(&map);
    if args.json {
        let sections: Vec<_> = sections
            .iter()
            .map(|s| {
                json!({
                    "kind": s.name,
                    "kind_id": s.kind.0,
                    "offset": s.offset,
                    "length": s.length,
                    "count": s.count,
                    "elem_size": s.elem_size,
                    "checksum_ok": s.checksum_ok,
                })
            })
            .collect();
        let meta = map.meta();
        let report = json!({
            "path": args.map.display().to_string(),
            "version": summary.version,
            "bytes": map.as_bytes().len(),
            "cameras": map.cameras().len(),
            "images": map.images().len(),
            "points": map.points().len(),
            "observations": map.observations().len(),
            "descriptor_dim": meta.descriptor_dim.get(),
            "descriptor_kind": map.descriptor_kind().name(),
            "global_dim": meta.global_dim.get(),
            "global_source_dim": meta.global_source_dim.get(),
            "has_labels": meta.has_labels.get() != 0,
            "origin": map.meta().origin().to_array(),
            "grid": [meta.grid_nu.get(), meta.grid_nv.get()],
            "grid_cell_size": meta.grid_cell_size.get(),
            "max_d_max": meta.max_d_max.get(),
            "labels": summary.labels_json(),
            "sections": sections,
            "verified": !args.no_verify,
            "checksums_ok": ok,
            "error": error,
        });
        println!("{report}");
    } else {
        print_text(&args, &map, &summary, &sections, ok, error.as_deref());
    }
    Ok(if ok { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

struct Summary {
    version: String,
    /// `(class name, number of points)` in trainId order, "ignore" (255) last; only
    /// labels that occur.
    labels: Vec<(&'static str, u64)>,
}

impl Summary {
    fn of(map: &Map) -> Self {
        let mut counts = [0u64; 256];
        for point in map.points() {
            counts[usize::from(point.label)] += 1;
        }
        let labels = (0..=255u8).zip(counts).filter(|(_, n)| *n > 0).map(|(label, n)| (class_name(label), n)).collect();
        Summary { version: format!("{}.{}", semloc::map::layout::VERSION_MAJOR, map.version_minor()), labels }
    }

    /// Class name -> count. Labels outside the class list all count as "invalid".
    fn labels_json(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut out = serde_json::Map::new();
        for (name, n) in &self.labels {
            let total = out.get(*name).and_then(|v| v.as_u64()).unwrap_or(0) + n;
            out.insert((*name).to_string(), total.into());
        }
        out
    }
}

fn print_text(args: &Args, map: &Map, summary: &Summary, sections: &[SectionReport], ok: bool, error: Option<&str>) {
    let meta = map.meta();
    let origin = meta.origin();
    println!("map {}", args.map.display());
    println!("  format version {}, {} bytes", summary.version, map.as_bytes().len());
    println!(
        "  cameras {}, images {}, points {}, observations {}",
        map.cameras().len(),
        map.images().len(),
        map.points().len(),
        map.observations().len()
    );
    println!(
        "  local descriptors: {} x {} (scale {})",
        meta.descriptor_dim.get(),
        map.descriptor_kind().name(),
        meta.descriptor_scale.get()
    );
    match (meta.global_dim.get(), map.pca().is_some()) {
        (0, _) => println!("  global descriptors: none"),
        (dim, true) => println!("  global descriptors: {dim} (PCA from {})", meta.global_source_dim.get()),
        (dim, false) => println!("  global descriptors: {dim}"),
    }
    println!("  origin (world): [{:.3}, {:.3}, {:.3}]", origin.x, origin.y, origin.z);
    println!(
        "  grid: {} x {} cells of {} map units, max d_max {}",
        meta.grid_nu.get(),
        meta.grid_nv.get(),
        meta.grid_cell_size.get(),
        meta.max_d_max.get()
    );
    println!("  labels ({}):", if meta.has_labels.get() != 0 { "labelled" } else { "unlabelled" });
    for (name, count) in &summary.labels {
        println!("    {name:<14} {count:>10}");
    }
    if sections.is_empty() {
        println!("  sections: not verified (--no-verify)");
    } else {
        println!("  sections:");
        println!("    {:<14} {:>12} {:>12} {:>10}  checksum", "kind", "offset", "bytes", "count");
        for s in sections {
            let status = if s.checksum_ok { "ok" } else { "DAMAGED" };
            println!("    {:<14} {:>12} {:>12} {:>10}  {status}", display_kind(s), s.offset, s.length, s.count);
        }
    }
    if let Some(text) = map.provenance() {
        println!("  provenance: {text}");
    }
    match (ok, error) {
        (true, _) if sections.is_empty() => println!("checksums: not checked"),
        (true, _) => println!("checksums: ok"),
        (false, Some(err)) => println!("checksums: FAILED: {err}"),
        (false, None) => println!("checksums: FAILED"),
    }
}

fn display_kind(s: &SectionReport) -> String {
    if s.kind.is_known() { s.name.to_string() } else { format!("UNKNOWN({})", s.kind.0) }
}
