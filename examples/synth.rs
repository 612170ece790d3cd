//! Render a synthetic BOP dataset with reference-set files.
//!
//! cargo run --release --example synth -- --out /tmp/synth --seed 1 --objects 2 --views 40

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use mfos::data::synth::{generate_with, NpyImages, PhotoAssets, SynthConfig, SynthStyle};
use mfos::data::PlyFormat;

#[derive(Parser, Debug)]
#[command(about = "Render textured objects into a BOP-format dataset (train = references, test = queries)")]
struct Args {
    /// Output dataset root.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, default_value_t = 2)]
    objects: u32,
    /// Views per object.
    #[arg(long, default_value_t = 40)]
    views: u32,
    /// The first N views of each object are references (split `train`, listed
    /// in refsets/obj_XXXXXX.json); the rest are queries (split `test`).
    #[arg(long, default_value_t = 16)]
    refs: u32,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = 256)]
    size: u32,
    /// Focal length in pixels (default: 1.1 x size).
    #[arg(long)]
    focal: Option<f64>,
    /// Smallest and largest projected object size, fraction of the image side.
    #[arg(long, default_value_t = 0.35)]
    min_fill: f64,
    #[arg(long, default_value_t = 0.7)]
    max_fill: f64,
    /// Write models as ASCII PLY instead of binary.
    #[arg(long)]
    ascii_ply: bool,
    /// classic: single primitives, checker/stripe/noise textures; rich: also
    /// compositions, coloured-noise textures, distractors (training data).
    #[arg(long, value_enum, default_value_t = Style::Classic)]
    style: Style,
    /// Write each scene's images as one rgb.npy array instead of PNGs and masks
    /// (training data for machines without an image decoder; not a BOP set).
    #[arg(long)]
    npy: bool,
    /// The shared data folder for --style photo (textures/dtd, textures/polyhaven, objects/ycb, backgrounds/bsds500).
    #[arg(long, default_value = "../shared/data")]
    photo_data: std::path::PathBuf,
    /// The queries (test split) follow one smooth camera path around the
    /// object in image order, like a video (for `estimate --track`).
    #[arg(long)]
    sequence: bool,
    /// Fraction of the objects (photo / scan styles) placed in an HDR
    /// environment of --photo-data's backgrounds/hdri, lit to match, instead
    /// of over a background photo.
    #[arg(long, default_value_t = 0.0)]
    hdri: f64,
    /// The queries (test split) put the object anywhere in the image, not
    /// centred (uncropped photos, to measure detection).
    #[arg(long)]
    scatter: bool,
    /// Print only the summary line, not one line per object.
    #[arg(long)]
    quiet: bool,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Style {
    Classic,
    Rich,
    /// Rich shapes with photo textures, real photo backgrounds and camera defects (needs --photo-data).
    Photo,
    /// The YCB scans (objects/ycb of --photo-data) with their photo textures, photo's backgrounds and defects.
    Scan,
}

fn main() {
    let a = Args::parse();
    let cfg = SynthConfig {
        seed: a.seed,
        objects: a.objects,
        views: a.views,
        refs: a.refs.min(a.views),
        width: a.size,
        height: a.size,
        focal: a.focal.unwrap_or(1.1 * a.size as f64),
        fill: (a.min_fill, a.max_fill),
        ply_format: if a.ascii_ply { PlyFormat::Ascii } else { PlyFormat::BinaryLittleEndian },
        style: match a.style {
            Style::Classic => SynthStyle::Classic,
            Style::Rich => SynthStyle::Rich,
            Style::Photo => SynthStyle::Photo,
            Style::Scan => SynthStyle::Scan,
        },
        npy: if a.npy { NpyImages::Only } else { NpyImages::No },
        sequence: a.sequence,
        hdri: a.hdri,
        scatter: a.scatter,
    };
    let bar = ProgressBar::new((cfg.objects * cfg.views) as u64);
    if let Ok(style) = ProgressStyle::with_template("{bar:40} {pos}/{len} images {elapsed_precise} eta {eta}") {
        bar.set_style(style);
    }
    let start = Instant::now();
    let assets = match cfg.style {
        SynthStyle::Photo | SynthStyle::Scan => match PhotoAssets::from_shared(&a.photo_data) {
            Ok(x) => Some(x),
            Err(e) => {
                eprintln!("synth: photo assets from {}: {}", a.photo_data.display(), mfos::error_chain(&e));
                std::process::exit(1);
            }
        },
        _ => None,
    };
    let result = generate_with(&a.out, &cfg, assets.as_ref(), |done, _| bar.set_position(done as u64));
    bar.finish_and_clear();
    match result {
        Ok(s) => {
            println!("{} images in {:.2} s -> {}", s.images, start.elapsed().as_secs_f64(), a.out.display());
            for ((id, shape), refset) in s.objects.iter().zip(&s.refsets).filter(|_| !a.quiet) {
                println!("  object {id}: {shape:?}, references {}", refset.display());
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
