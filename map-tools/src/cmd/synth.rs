//! `map-tools synth`: generate a RobotCar-Seasons-like dataset folder.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::synth::layout::{Layout, generate_and_write_robotcar, robotcar_config};
use crate::synth::{DescriptorModel, Size, SynthConfig, generate_and_write};

/// Arguments of `map-tools synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// World size: tiny (unit tests), small (demo), city (benchmarks).
    #[arg(long, value_enum, default_value = "small")]
    pub size: Size,
    /// Seed of every random stream (same seed, same bytes).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output dataset folder.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// SIMPLE_RADIAL distortion coefficient k of the camera.
    #[arg(long, default_value_t = 0.0)]
    pub radial_k: f64,
    /// Focal length in pixels.
    #[arg(long)]
    pub focal: Option<f64>,
    /// Queries per condition (default: the preset's).
    #[arg(long)]
    pub queries_per_condition: Option<u32>,
    /// Database image spacing in metres (default: the preset's).
    #[arg(long)]
    pub db_spacing: Option<f64>,
    /// Number of aliased facade modules (default: the preset's).
    #[arg(long)]
    pub alias_groups: Option<u32>,
    /// Places per aliased module.
    #[arg(long)]
    pub alias_copies: Option<u32>,
    /// Label images are the camera size divided by this.
    #[arg(long)]
    pub label_scale: Option<u32>,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Folder layout: semloc's dataset folder, or RobotCar Seasons' names and files
    /// (NVM model, intrinsics files, per-condition query lists; 1024 x 1024 images, focal
    /// 400 unless --focal).
    #[arg(long, value_enum, default_value = "default")]
    pub layout: Layout,
    /// Local descriptor statistics: independent dimensions (isotropic), or real SIFT's
    /// principal-component spectrum for descriptors and noise (sift-like; see
    /// docs/synthetic-world.md).
    #[arg(long, value_enum, default_value = "isotropic")]
    pub descriptor_model: DescriptorModel,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut config = SynthConfig::preset(args.size, args.seed);
    config.radial_k = args.radial_k;
    config.threads = args.threads;
    config.progress = true;
    config.descriptors = args.descriptor_model;
    if let Some(f) = args.focal {
        config.focal = f;
    }
    if let Some(q) = args.queries_per_condition {
        config.drive.queries_per_condition = q;
    }
    if let Some(s) = args.db_spacing {
        anyhow::ensure!(s > 0.1, "--db-spacing must be more than 0.1 m");
        config.drive.db_spacing = s;
    }
    if let Some(g) = args.alias_groups {
        config.world.alias_groups = g;
    }
    if let Some(c) = args.alias_copies {
        config.world.alias_copies = c;
    }
    if let Some(s) = args.label_scale {
        anyhow::ensure!(s >= 1, "--label-scale must be at least 1");
        config.label_scale = s;
    }
    let s = match args.layout {
        Layout::Default => generate_and_write(&config, &args.output)?,
        Layout::RobotCar => {
            robotcar_config(&mut config, args.focal.is_some())?;
            let started = std::time::Instant::now();
            let mut s = generate_and_write_robotcar(&config, &args.output)?.summary();
            s.write_secs = started.elapsed().as_secs_f64();
            s
        }
    };
    println!("synth {:?} seed {} -> {} ({:?} layout)", args.size, args.seed, args.output.display(), args.layout);
    println!("  route           {:.0} m", s.route_length);
    println!("  db images       {}", s.db_images);
    println!("  landmarks       {}", s.landmarks);
    println!("  sfm points      {}", s.points);
    println!("  observations    {} ({:.1} per point)", s.observations, s.observations as f64 / s.points.max(1) as f64);
    println!("  keypoints/db    {:.0}", s.mean_db_keypoints);
    let total: usize = s.queries_per_condition.iter().map(|(_, n)| n).sum();
    println!("  queries         {total}");
    for (name, n) in &s.queries_per_condition {
        println!("    {name:<12} {n}");
    }
    println!("  time            {:.2} s generate + {:.2} s write", s.generate_secs, s.write_secs);
    Ok(ExitCode::SUCCESS)
}
