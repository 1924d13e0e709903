//! `vca-dataset`: moves episodes between this project's MCAP recordings and LeRobot v3
//! datasets (see `vca_recorder::lerobot`).
//!
//! ```text
//! vca-dataset export --episodes DIR --out LEROBOT_DIR [--cameras head,wrist_left,wrist_right]
//!                    [--masked-views head] [--mask-class 0] [--fps N] [--robot-type NAME]
//!                    [--images video|png] [--video-codec av1|h264] [--crf 30]
//! vca-dataset import --lerobot LEROBOT_DIR --out DIR [--robot NAME] [--mask-class 0]
//! ```

use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use vca_recorder::lerobot::{
    ExportOptions, ImageStorage, ImportOptions, VideoCodec, VideoOptions, export, import,
};

/// Exports recorded episodes to a LeRobot v3 dataset, or imports one as episodes.
///
/// Export: the frames are the training dataset's samples (every policy timestep with a recent
/// frame of every camera, idle ones included): `observation.state` (proprio), `action` (the
/// commanded action of the tick), `observation.images.<camera>` (mp4 video features as LeRobot
/// writes them: AV1, yuv420p, a keyframe every 2 frames, crf 30; or RGB PNG image features) and
/// `observation.mask.<view>` (the mask of one class, a grey PNG: 0 background, 255 object),
/// with the task from each episode's metadata and `meta/stats.json`. Load it with
/// `LeRobotDataset(repo_id, root=OUT)`.
///
/// Import: a LeRobot v3 dataset whose cameras are image features or (in a build with the
/// `video` feature) mp4 video features, one MCAP file per episode, read by `vca-train
/// --episodes DIR` (with `--robot` naming the cameras, it takes the state and action sizes
/// from them). Any state and action size: a VCA proprio state (10 values for one arm, 29 for
/// two) keeps its arms, another robot's state (e.g. joint positions) is carried as it is.
#[derive(Debug, Parser)]
#[command(name = "vca-dataset", version)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// MCAP episodes to a new LeRobot v3 dataset (cameras as mp4 video features or PNG images).
    Export {
        /// Folder of `*.mcap` episodes (damaged files are skipped with a warning).
        #[arg(long)]
        episodes: PathBuf,
        /// The dataset's root folder (must not exist or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Cameras to export, comma-separated, as `observation.images.<camera>`.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "head,wrist_left,wrist_right"
        )]
        cameras: Vec<String>,
        /// Views whose masks are exported as `observation.mask.<view>` (empty: none).
        #[arg(long, value_delimiter = ',', default_value = "head")]
        masked_views: Vec<String>,
        /// The mask class exported.
        #[arg(long, default_value_t = 0)]
        mask_class: u8,
        /// Frames per second written to info.json (default: the median timestep interval).
        #[arg(long)]
        fps: Option<u32>,
        /// `robot_type` in info.json (default: the robot named in the episodes' metadata).
        #[arg(long)]
        robot_type: Option<String>,
        /// How the cameras are stored: video (mp4 files under videos/, LeRobot's usual form,
        /// lossy; needs a build with the `video` feature) or png (image features in the
        /// parquet files, lossless). Default: video where this build has it, else png.
        #[arg(long)]
        images: Option<Images>,
        /// The video codec: av1 (SVT-AV1, LeRobot's default) or h264 (x264). Default: av1
        /// where the frames are at least 64x64 (SVT-AV1's smallest), else h264.
        #[arg(long, value_enum)]
        video_codec: Option<VideoCodec>,
        /// The video's constant rate factor (lower: better and larger; LeRobot's default 30).
        #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(0..=63))]
        crf: u32,
    },
    /// A LeRobot v3 dataset to MCAP episodes (one file per episode).
    Import {
        /// The dataset's root folder (holding meta/info.json).
        #[arg(long)]
        lerobot: PathBuf,
        /// Folder of the episode files (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Robot name of the topics (default: the dataset's robot_type, else `lerobot`).
        #[arg(long)]
        robot: Option<String>,
        /// The class id the `observation.mask.*` features become.
        #[arg(long, default_value_t = 0)]
        mask_class: u8,
    },
}

/// `--images`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Images {
    /// mp4 video features.
    Video,
    /// PNG image features.
    Png,
}

fn bar() -> ProgressBar {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} frames {per_sec} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar
}

fn main() -> anyhow::Result<()> {
    vca_bus::logging::init();
    match Args::parse().command {
        Command::Export {
            episodes,
            out,
            cameras,
            masked_views,
            mask_class,
            fps,
            robot_type,
            images,
            video_codec,
            crf,
        } => {
            let video = VideoOptions {
                codec: video_codec,
                crf,
                ..VideoOptions::default()
            };
            let images = match images {
                Some(Images::Video) => ImageStorage::Video(video),
                Some(Images::Png) => ImageStorage::Png,
                None => match ImageStorage::default() {
                    ImageStorage::Video(_) => ImageStorage::Video(video),
                    png => png,
                },
            };
            let options = ExportOptions {
                cameras,
                masked_views: masked_views.into_iter().filter(|v| !v.is_empty()).collect(),
                mask_class,
                fps,
                robot_type,
                images,
                ..ExportOptions::default()
            };
            let bar = bar();
            bar.set_message("export");
            let s = export(&episodes, &out, &options, &mut |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })
            .with_context(|| format!("exporting {} to {}", episodes.display(), out.display()))?;
            bar.finish_and_clear();
            for skipped in &s.skipped {
                eprintln!("skipped: {skipped}");
            }
            println!(
                "{}: {} episodes, {} frames, {} tasks, {} data files, {} video files, {} fps",
                s.root.display(),
                s.episodes,
                s.frames,
                s.tasks,
                s.data_files,
                s.video_files,
                s.fps
            );
        }
        Command::Import {
            lerobot,
            out,
            robot,
            mask_class,
        } => {
            let bar = bar();
            bar.set_message("import");
            let s = import(
                &lerobot,
                &out,
                &ImportOptions { robot, mask_class },
                &mut |done, total| {
                    bar.set_length(total as u64);
                    bar.set_position(done as u64);
                },
            )
            .with_context(|| format!("importing {} into {}", lerobot.display(), out.display()))?;
            bar.finish_and_clear();
            if !s.ignored.is_empty() {
                eprintln!("not imported: {}", s.ignored.join(", "));
            }
            let (state, arms) = s.state;
            let layout = match arms {
                0 => "another robot's layout".to_owned(),
                n => format!("VCA's layout, {n} arm(s)"),
            };
            println!(
                "{}: {} episodes, {} frames, cameras {:?}, masks {:?}, state {state} values \
                 ({layout}), actions {} values",
                out.display(),
                s.files.len(),
                s.frames,
                s.cameras,
                s.masked_views,
                s.action_dim
            );
        }
    }
    Ok(())
}
