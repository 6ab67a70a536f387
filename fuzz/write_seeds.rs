//! Writes the seed corpus of generated maps for the `map_from_bytes` fuzz target: several
//! `ExampleMap` seeds, f16 and i8 descriptor variants, a map without global descriptors,
//! an empty map, and a map with unknown sections as a later minor version would write.
//! Usage: `cargo run --manifest-path fuzz/Cargo.toml --bin write_seeds -- OUT_DIR`
//! (called by `fuzz/make_corpus.sh`).

use std::path::PathBuf;

use semloc::map::{ExampleMap, MapContents, MapMeta, SectionKind, U32, write_map};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args_os()
            .nth(1)
            .ok_or("usage: write_seeds OUT_DIR")?,
    );
    std::fs::create_dir_all(&out)?;
    let write =
        |name: &str, contents: &MapContents<'_>| -> Result<(), Box<dyn std::error::Error>> {
            let mut bytes = Vec::new();
            write_map(&mut bytes, contents)?;
            std::fs::write(out.join(name), &bytes)?;
            println!("{name}: {} bytes", bytes.len());
            Ok(())
        };

    for seed in [1, 2, 3, 42] {
        let example = ExampleMap::new(seed);
        write(&format!("example_{seed}.semloc"), &example.contents())?;
    }

    let example = ExampleMap::new(7);
    let mut meta = example.meta;
    meta.descriptor_kind = U32::new(1);
    let wide: Vec<u8> = example
        .descriptors
        .iter()
        .flat_map(|b| [*b, 0x3c])
        .collect();
    write(
        "example_f16.semloc",
        &MapContents {
            meta,
            descriptors: &wide,
            descriptor_source: None,
            ..example.contents()
        },
    )?;

    let mut meta = example.meta;
    meta.descriptor_kind = U32::new(2);
    meta.descriptor_scale = semloc::map::F32::new(0.01);
    write(
        "example_i8.semloc",
        &MapContents {
            meta,
            ..example.contents()
        },
    )?;

    let mut meta = example.meta;
    meta.global_dim = U32::new(0);
    meta.global_source_dim = U32::new(0);
    write(
        "example_no_global.semloc",
        &MapContents {
            meta,
            global: None,
            pca: None,
            provenance: None,
            ..example.contents()
        },
    )?;

    let extra: [(SectionKind, &[u8]); 2] =
        [(SectionKind(1000), b"future data"), (SectionKind(77), &[])];
    write(
        "example_extra_sections.semloc",
        &MapContents {
            extra_sections: &extra,
            ..example.contents()
        },
    )?;

    let empty = MapContents::empty(MapMeta {
        descriptor_dim: U32::new(128),
        ..MapMeta::default()
    });
    write("empty.semloc", &empty)?;
    Ok(())
}
