//! Command-line arguments of `infer`.

use std::path::PathBuf;

use clap::Parser;
use omnitrack_data::dataset::Format;
use omnitrack_infer::Mode;
use omnitrack_infer::network::NormStatistics;

/// Tracks every sequence of a panoramic data set with a trained OmniTrack++ network and writes
/// one `<seq>.txt` result file per sequence; when the data set has ground truth, prints the
/// HOTA, CLEAR, Identity and OSPA metrics and writes them to `<out>/metrics.json`.
///
/// With no arguments: the newest training run's checkpoint (else the shipped one) on the
/// synthetic test split.
#[derive(Debug, Parser)]
#[command(name = "infer", version)]
pub struct Cli {
    /// Checkpoint to run: a training run folder or a checkpoint folder (holding `state.json`).
    /// A run folder means its best-validation network (`best/`) when it has one, else its
    /// latest checkpoint (`checkpoint/`); name `<run>/checkpoint` for the latest. Default: the
    /// newest run under `runs/` that has a checkpoint, else the shipped network
    /// (`checkpoints/small-synth/`, built into the binary, so found from any working folder).
    #[arg(long, value_name = "RUN_DIR")]
    pub checkpoint: Option<PathBuf>,

    /// Data-set root: sequence folders in the MOTChallenge layout (`<seq>/seqinfo.ini`,
    /// `<seq>/img1/`, optional `<seq>/gt/gt.txt`) or a JRDB root (`images/image_stitched/`,
    /// optional `labels/labels_2d_stitched/`). Default: the synthetic test split, generated
    /// into `<out>/synth-test/`.
    #[arg(long, value_name = "DIR")]
    pub input: Option<PathBuf>,

    /// Layout of `--input` and of the result files: `mot` (MOTChallenge text) or `jrdb` (the
    /// KITTI-like JRDB submission format). Default: detected from `--input` (JRDB when it has
    /// `labels/labels_2d_stitched/` or `images/image_stitched/`).
    #[arg(long, value_name = "mot|jrdb")]
    pub format: Option<Format>,

    /// Folder for the result files, `metrics.json`, the visualisation and the generated
    /// synthetic data. Default: a new `runs/infer-<unix time>/`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Tracklet Management mode: `e2e` (end-to-end branch only), `tbd` (tracking by
    /// detection only), `ensemble` (both, fused) or `auto` (the branch controller chooses per
    /// frame from the scene).
    #[arg(long, value_name = "e2e|tbd|ensemble|auto", default_value = "auto")]
    pub mode: Mode,

    /// Statistics the backbone's BatchNorms normalise each frame with: `frame` (its own, as
    /// training at batch 1 did) or `running` (the averages saved with the network, folded into
    /// the convolutions: a little faster, and the same on frames like the training ones). On
    /// the held-out families `frame` scores far higher (docs/results.md, "BatchNorm at batch 1").
    #[arg(long, value_name = "frame|running", value_enum, default_value_t = NormStatistics::default())]
    pub norm: NormStatistics,

    /// Also write every frame with its tracks drawn (box, id, recent trajectory) as
    /// `<out>/vis/<seq>/<frame:06>.png`.
    #[arg(long)]
    pub visualize: bool,

    /// Tracklet Management thresholds as JSON (`ManagerConfig`: `e2e`, `tbd`, `ensemble`,
    /// `controller`, `lifecycle`, `kalman`, `duplicate_iou`, ...). Fields left out keep their
    /// defaults, e.g. `{"tbd": {"new_track_thresh": 0.8}}`; every value is named (an array is
    /// refused). Default: the checkpoint's own `tracker-<mode>.json` when it has one (the
    /// shipped network has `tracker-e2e.json`, tuned for it), else the built-in thresholds;
    /// `{}` gives the built-in ones.
    #[arg(long, value_name = "FILE")]
    pub tracker_config: Option<PathBuf>,

    /// Track a frame whose image cannot be read (or has another size than its sequence) as a
    /// frame in which nothing was seen, instead of stopping: every track misses it (and ends if
    /// it stays unseen longer than the lost buffer), nothing is written or drawn for it, and the
    /// count is printed at the end. A frame whose image is missing is left out when reading,
    /// with a warning line that counts it. Default: stop at such a frame, naming the file.
    #[arg(long)]
    pub skip_bad_frames: bool,

    /// Track only these sequences (comma-separated names). Default: all of them.
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub seqs: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn arguments_parse_with_defaults() {
        Cli::command().debug_assert();
        let cli = Cli::try_parse_from(["infer"]).unwrap();
        assert_eq!(cli.mode, Mode::Auto);
        assert!(cli.input.is_none() && cli.format.is_none() && !cli.visualize);
        assert!(!cli.skip_bad_frames);
        assert_eq!(cli.norm, NormStatistics::Frame);
        let cli = Cli::try_parse_from([
            "infer",
            "--mode",
            "tbd",
            "--format",
            "jrdb",
            "--seqs",
            "a,b",
            "--visualize",
            "--skip-bad-frames",
            "--norm",
            "running",
        ])
        .unwrap();
        assert!(cli.skip_bad_frames);
        assert_eq!(cli.norm, NormStatistics::Running);
        assert_eq!(cli.mode, Mode::Tbd);
        assert_eq!(cli.format, Some(Format::Jrdb));
        assert_eq!(cli.seqs, ["a", "b"]);
        assert!(Cli::try_parse_from(["infer", "--mode", "fast"]).is_err());
        assert!(Cli::try_parse_from(["infer", "--format", "kitti"]).is_err());
        assert!(Cli::try_parse_from(["infer", "--norm", "batch"]).is_err());
    }
}
