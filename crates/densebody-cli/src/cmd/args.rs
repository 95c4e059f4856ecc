//! Flags shared by `reconstruct` and `batch`, parsed once into the pipeline's typed
//! options.

use std::path::{Path, PathBuf};

use densebody_body::BodyModel;

use densebody_pipeline::{
    Influences, Pipeline, PipelineOptions, PoseModelChoice, ReconstructOptions, RestPose,
    RigPreset, TemplatePredictor,
};

/// `--rig`.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum RigArg {
    Mixamo,
    #[value(alias = "game_engine")]
    GameEngine,
    Cmu,
    Full,
}

/// `--rest-pose`.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum RestPoseArg {
    /// The model's A-pose.
    A,
    /// T-pose: arms horizontal.
    T,
    /// The photo's pose.
    Fitted,
}

/// `--influences`.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum InfluencesArg {
    #[value(name = "4")]
    Four,
    #[value(name = "8")]
    Eight,
}

/// Where the network and body model come from.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PipelineArgs {
    /// Network weights (.safetensors). Default: $DENSEBODY_WEIGHTS, else
    /// share/densebody/densebody_default.safetensors next to the binary, else the
    /// checkout's assets/weights/densebody_default.safetensors.
    #[arg(long, value_name = "W.safetensors")]
    pub weights: Option<PathBuf>,
    /// Body model (.safetensors asset, SMPL .npz/.pkl); default: the embedded model.
    #[arg(long, value_name = "MODEL")]
    pub body: Option<PathBuf>,
    /// One network pass per crop instead of averaging it with the mirrored crop's
    /// (faster, slightly less accurate; docs/evaluation.md).
    #[arg(long)]
    pub no_flip_test: bool,
    /// Folder with the person detector and landmark model (pose_detection.onnx,
    /// pose_landmark_heavy.onnx). Default: $DENSEBODY_POSE_DIR, else
    /// share/densebody/pose next to the binary, else the checkout's assets/pose.
    #[arg(long, value_name = "DIR", conflicts_with = "no_pose_model")]
    pub pose_model: Option<PathBuf>,
    /// No person detector: the network frames the person and the fit uses the
    /// dense map alone (the pipeline before the pose model; for comparison).
    #[arg(long)]
    pub no_pose_model: bool,
    /// Test only: replace the network by the body model's rest template standing in
    /// the middle of every crop (exercises framing, fitting and export without
    /// trained weights).
    #[arg(long, hide = true)]
    pub test_template_predictor: bool,
}

impl PipelineArgs {
    /// Loads the pipeline these flags describe.
    pub fn load(&self) -> anyhow::Result<Pipeline> {
        let opts = PipelineOptions {
            weights: self.weights.clone(),
            body: self.body.clone(),
            flip_test: !self.no_flip_test,
            pose: match (&self.pose_model, self.no_pose_model) {
                (_, true) => PoseModelChoice::Off,
                (Some(d), false) => PoseModelChoice::Dir(d.clone()),
                (None, false) => PoseModelChoice::Default,
            },
        };
        let pipeline = if self.test_template_predictor {
            let model = load_body(opts.body.as_deref())?;
            let predictor = TemplatePredictor::new(&model, 128).map_err(crate::exit::pipeline)?;
            Pipeline::new(model, Box::new(predictor)).and_then(|p| p.with_pose_choice(&opts.pose))
        } else {
            Pipeline::load(&opts)
        };
        pipeline.map_err(crate::exit::pipeline)
    }
}

/// The body model of `--body PATH` (a bad file is exit 3), or the embedded one:
/// the one loader of every command's `--body`.
pub fn load_body(path: Option<&Path>) -> anyhow::Result<BodyModel> {
    densebody_pipeline::load_body(path).map_err(crate::exit::pipeline)
}

/// How the avatar is exported.
#[derive(clap::Args, Debug, Clone)]
pub struct ExportArgs {
    /// Skeleton of the exported avatar.
    #[arg(long, value_enum, default_value = "full", ignore_case = true)]
    pub rig: RigArg,
    /// Bind pose of the exported skin: a (the model's A-pose), t (T-pose) or fitted
    /// (the photo's pose). With a and t the photo's pose is the skeleton's pose.
    #[arg(long, value_enum, default_value = "a", ignore_case = true)]
    pub rest_pose: RestPoseArg,
    /// Export the shape basis as blend shapes (shape keys).
    #[arg(long)]
    pub shape_keys: bool,
    /// Project the photo onto the mesh as its texture.
    #[arg(long)]
    pub texture: bool,
    /// Skin influences per vertex: 4 (every engine) or 8 (glTF JOINTS_1/WEIGHTS_1,
    /// USD elementSize 8).
    #[arg(long, value_enum, default_value = "4")]
    pub influences: InfluencesArg,
}

impl ExportArgs {
    /// The pipeline's options.
    pub fn options(&self) -> ReconstructOptions {
        ReconstructOptions {
            rig: match self.rig {
                RigArg::Mixamo => RigPreset::Mixamo,
                RigArg::GameEngine => RigPreset::GameEngine,
                RigArg::Cmu => RigPreset::Cmu,
                RigArg::Full => RigPreset::Full,
            },
            rest_pose: match self.rest_pose {
                RestPoseArg::A => RestPose::A,
                RestPoseArg::T => RestPose::T,
                RestPoseArg::Fitted => RestPose::Fitted,
            },
            shape_keys: self.shape_keys,
            texture: self.texture,
            influences: match self.influences {
                InfluencesArg::Four => Influences::Four,
                InfluencesArg::Eight => Influences::Eight,
            },
        }
    }
}

/// The counting progress bar of `synth`, `landmarks` and `eval`: `len` items
/// (0: set later), `prefix` before the bar, `unit` after the count; hidden when
/// stderr is not a terminal.
pub fn counter_bar(len: u64, prefix: &str, unit: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(len);
    let template = format!("{prefix}{{bar:40}} {{pos}}/{{len}} {unit}, {{per_sec}}, eta {{eta}}");
    if let Ok(style) = indicatif::ProgressStyle::with_template(&template) {
        pb.set_style(style);
    }
    pb
}
