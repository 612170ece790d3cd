//! Your own object: import a real capture (COLMAP, NeRF `transforms.json`,
//! LLFF `poses_bounds.npy`) as a reference set, with the object's box found
//! in it and a figure to check it.
//!
//! ```text
//! cargo run --release --example capture -- import ../shared/data/captures/beer_can --out out/beer/refset.json
//! cargo run --release --example capture -- import <folder> --out out/obj/refset.json --every 4 --bop out/obj/bop
//! cargo run --release --example capture -- import <folder> --out r.json --box 0.1,0,0.2,0.3,0.3,0.5,0,0,30
//! cargo run --release --example evaluate -- out/obj/bop --oracle          # the held-out frames
//! cargo run --release --example estimate -- --refs out/obj/refset.json --query photo.jpg --box x,y,w,h
//! ```

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use mfos::capture::{import, ImportOptions, MaskSource};
use mfos::data::capture::CaptureFormat;

#[derive(Parser, Debug)]
#[command(about = "Import a real capture (COLMAP, NeRF transforms.json, LLFF) as an MFOS reference set")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Read the capture, undistort, find the box, write the reference set, its images, the box figure.
    Import(ImportArgs),
}

#[derive(clap::Args, Debug)]
struct ImportArgs {
    /// The capture folder (images/ + sparse/0/, transforms*.json or poses_bounds.npy).
    folder: PathBuf,
    /// The reference-set JSON to write (images, figure and summary go beside it).
    #[arg(long)]
    out: PathBuf,
    /// Pose format: colmap, colmap-text, nerf, llff (default: detected).
    #[arg(long, value_parser = parse_format)]
    format: Option<CaptureFormat>,
    /// Folder of object masks (named like the images; white / opaque = object).
    /// Default: masks/, mask/ or images_mask/ in the capture when present.
    #[arg(long, conflicts_with = "no_masks")]
    masks: Option<PathBuf>,
    /// Ignore masks even when the capture has them.
    #[arg(long)]
    no_masks: bool,
    /// The box in capture coordinates: cx,cy,cz,sx,sy,sz[,rx,ry,rz] (degrees, R = Rz Ry Rx).
    #[arg(long = "box", value_delimiter = ',', allow_hyphen_values = true, num_args = 1)]
    object_box: Option<Vec<f64>>,
    /// Downscale images so the longer side is at most this many pixels.
    #[arg(long)]
    max_side: Option<u32>,
    /// Also hold out every N-th frame as a query (frames i with i % N == N/2, or --offset).
    #[arg(long)]
    every: Option<usize>,
    /// Which frame of every N is the query (default N/2).
    #[arg(long, requires = "every")]
    offset: Option<usize>,
    /// The every-N-th frames are the references and all the others the
    /// queries (in capture order: a sequence for `track`).
    #[arg(long, requires = "every")]
    invert: bool,
    /// Write a BOP folder: train = references, test = held-out queries with ground truth
    /// (and `mask_visib/` when the capture has masks).
    #[arg(long)]
    bop: Option<PathBuf>,
    /// In the BOP folder, the copy task instead: train = K references by FPS, test = the same frames.
    #[arg(long, requires = "bop")]
    copy_task: Option<usize>,
    /// Metres per capture unit (default 1: rotation errors and ADD(S)-0.1d do not depend on it).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Do not draw the box figure.
    #[arg(long)]
    no_figure: bool,
}

fn parse_format(s: &str) -> Result<CaptureFormat, String> {
    CaptureFormat::parse(s).ok_or_else(|| format!("unknown format {s:?} (colmap, colmap-text, nerf, llff)"))
}

fn main() -> ExitCode {
    let Cmd::Import(a) = Cli::parse().cmd;
    let opts = ImportOptions {
        format: a.format,
        masks: match (a.no_masks, a.masks) {
            (true, _) => MaskSource::None,
            (false, Some(d)) => MaskSource::Dir(d),
            (false, None) => MaskSource::Auto,
        },
        object_box: a.object_box,
        max_side: a.max_side,
        every: a.every,
        offset: a.offset,
        invert: a.invert,
        bop: a.bop,
        copy_task: a.copy_task,
        scale: a.scale,
        figure: !a.no_figure,
    };
    let t0 = Instant::now();
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("{msg:>24} [{bar:30}] {pos}/{len} {elapsed}").unwrap().progress_chars("=> "),
    );
    let mut progress = |stage: &str, done: usize, total: usize| {
        bar.set_message(stage.to_string());
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let report = match import(&a.folder, &a.out, &opts, &mut progress) {
        Ok(r) => r,
        Err(e) => {
            bar.abandon();
            eprintln!("capture import: {}", mfos::error_chain(&e));
            return ExitCode::FAILURE;
        }
    };
    bar.finish_and_clear();
    let queries = report.frames.iter().filter(|f| f.role == mfos::capture::Role::Query).count();
    println!("capture    {} ({})", a.folder.display(), report.format.name());
    for n in &report.notes {
        println!("note       {n}");
    }
    let f0 = &report.frames[0];
    println!(
        "frames     {} ({} references, {queries} held-out queries), {} x {} px, undistorted",
        report.frames.len(),
        report.frames.len() - queries,
        f0.width,
        f0.height
    );
    let b = report.object_box;
    let p = b.params();
    println!("box        {} ", report.box_source.name());
    println!(
        "           size {:.4} x {:.4} x {:.4} capture units ({:.4} x {:.4} x {:.4} m at --scale {})",
        b.size.x,
        b.size.y,
        b.size.z,
        b.size.x * report.scale,
        b.size.y * report.scale,
        b.size.z * report.scale,
        report.scale
    );
    println!("           --box {}", p.iter().map(|x| format!("{x:.6}")).collect::<Vec<_>>().join(","));
    if let Some((mean, min)) = report.mask_iou() {
        println!(
            "mask IoU   mean {mean:.3}, min {min:.3} over {} masked frames (projected box rectangle vs mask rectangle)",
            report.masks
        );
    }
    if let Some((mean, min)) = report.mask_coverage() {
        println!(
            "coverage   mean {:.2} %, min {:.2} % of the mask pixels inside the projected box",
            100.0 * mean,
            100.0 * min
        );
    }
    println!("wrote      {}", report.refset.display());
    println!("           {}", report.summary.display());
    if let Some(f) = &report.figure {
        println!("           {} (check the box by eye)", f.display());
    }
    if let Some(b) = &report.bop {
        println!(
            "           {} (BOP: evaluate runs on it; model = {} object points)",
            b.display(),
            report.model_points
        );
    }
    println!("time       {:.1} s", t0.elapsed().as_secs_f64());
    ExitCode::SUCCESS
}
