//! Pixel observations: MuJoCo's offscreen renderer (EGL) draws the task
//! from one of its cameras after every step, and the frame (RGB, uint8,
//! height x width x channel) replaces the vector observation, as
//! dm_control's pixel wrapper with `pixels_only` does.
//!
//! An EGL context belongs to the thread that made it, so renderers are kept
//! per thread (one per task and frame size) and made on first use; the
//! environment itself stays `Send` and renders on whichever thread steps it.

use std::cell::RefCell;

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::{MjRenderer, RendererError};
use serde::{Deserialize, Serialize};

use super::{Env, EnvError, EnvSpec, MjSim, PhysicsState, Step};

/// Colour channels of a frame (RGB).
pub const CHANNELS: usize = 3;

/// What Debian and Ubuntu call the libraries the software renderer needs.
pub const EGL_PACKAGES: &str = "libegl1 libegl-mesa0 libgl1-mesa-dri";

/// How a frame is rendered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RenderQuality {
    /// Shadows and multisampling off: with Mesa's software renderer 5 to 12
    /// times faster at 64 x 64 (docs/performance.md, "Rendering"), and at
    /// that size within 1.5 levels of the full picture on average.
    #[default]
    Fast,
    /// The model's own shadows and multisampling, as dm_control renders by
    /// default: the frames the paper's agents saw.
    Full,
}

impl RenderQuality {
    pub const ALL: [RenderQuality; 2] = [RenderQuality::Fast, RenderQuality::Full];

    pub fn name(self) -> &'static str {
        match self {
            RenderQuality::Fast => "fast",
            RenderQuality::Full => "full",
        }
    }
}

impl std::str::FromStr for RenderQuality {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        RenderQuality::ALL
            .into_iter()
            .find(|q| q.name() == text)
            .ok_or_else(|| format!("unknown render quality `{text}`: expected fast or full"))
    }
}

/// The size of a frame, and how it is rendered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameShape {
    pub height: usize,
    pub width: usize,
    /// Absent in checkpoints from before the option: fast, as they were
    /// rendered.
    #[serde(default)]
    pub quality: RenderQuality,
}

impl FrameShape {
    /// A square frame, rendered fast.
    pub fn square(size: usize) -> Self {
        Self {
            height: size,
            width: size,
            quality: RenderQuality::Fast,
        }
    }

    pub fn with_quality(self, quality: RenderQuality) -> Self {
        Self { quality, ..self }
    }

    /// Bytes of one frame.
    pub fn len(&self) -> usize {
        self.height * self.width * CHANNELS
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Why a frame could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "offscreen rendering needs EGL, which could not be opened ({detail}); on Debian or Ubuntu \
         install {EGL_PACKAGES} (`scripts/setup` does so when run as root)"
    )]
    NoEgl { detail: String },
    #[error(
        "a {height} x {width} frame is larger than the offscreen buffer of `{task}`'s model \
         ({buffer_height} x {buffer_width}); use a smaller image size"
    )]
    TooLarge {
        task: String,
        height: usize,
        width: usize,
        buffer_height: usize,
        buffer_width: usize,
    },
    #[error("`{task}` has no camera {camera} (its model has {cameras})")]
    NoCamera {
        task: String,
        camera: usize,
        cameras: usize,
    },
    #[error("pixel observations need a MuJoCo task; `{task}` has no simulation to draw")]
    NoSimulation { task: String },
    #[error("rendering `{task}` failed: {detail}")]
    Failed { task: String, detail: String },
}

fn describe(error: &RendererError) -> String {
    match std::error::Error::source(error) {
        Some(source) => format!("{error}: {source}"),
        None => error.to_string(),
    }
}

struct ThreadRenderer {
    task: String,
    shape: FrameShape,
    renderer: MjRenderer,
}

thread_local! {
    static RENDERERS: RefCell<Vec<ThreadRenderer>> = const { RefCell::new(Vec::new()) };
}

/// Draws the simulation's current state from fixed camera `camera` into
/// `out` (height x width x RGB, top row first), with this thread's
/// renderer for the task and size, made on first use.
pub fn render(
    task: &str,
    sim: &mut MjSim,
    camera: usize,
    shape: FrameShape,
    out: &mut [u8],
) -> Result<(), RenderError> {
    debug_assert_eq!(out.len(), shape.len());
    let failed = |e: RendererError| RenderError::Failed {
        task: task.to_string(),
        detail: describe(&e),
    };
    RENDERERS.with_borrow_mut(|renderers| {
        let index = match renderers.iter().position(|r| r.task == task && r.shape == shape) {
            Some(index) => index,
            None => {
                let renderer = MjRenderer::builder()
                    .width(shape.width as u32)
                    .height(shape.height as u32)
                    .rgb(true)
                    .depth(false)
                    .num_visual_internal_geom(100)
                    .build(sim.model())
                    .map_err(|e| match e {
                        RendererError::GlutinError(_) => RenderError::NoEgl { detail: describe(&e) },
                        other => failed(other),
                    })?;
                renderers.push(ThreadRenderer {
                    task: task.to_string(),
                    shape,
                    renderer,
                });
                renderers.len() - 1
            }
        };
        let renderer = &mut renderers[index].renderer;
        renderer.set_camera(MjvCamera::new_fixed(camera));
        renderer.sync_data(sim.data_mut()).map_err(failed)?;
        renderer.render().map_err(failed)?;
        let rgb = renderer.rgb_flat().ok_or_else(|| failed(RendererError::RgbDisabled))?;
        out.copy_from_slice(rgb);
        Ok(())
    })
}

/// Prepares a model for rendering at `shape`'s quality and checks that it
/// can be drawn at `shape` from `camera`. For [`RenderQuality::Fast`],
/// shadows and multisampling are turned off: with Mesa's software renderer
/// that is about 12 times faster at 64 x 64, and at that size they change
/// little; [`RenderQuality::Full`] keeps the model's own settings.
pub fn prepare(task: &str, sim: &mut MjSim, camera: usize, shape: FrameShape) -> Result<(), RenderError> {
    let cameras = sim.model().ffi().ncam as usize;
    if camera >= cameras {
        return Err(RenderError::NoCamera {
            task: task.to_string(),
            camera,
            cameras,
        });
    }
    let global = &sim.model().vis().global;
    let (buffer_width, buffer_height) = (global.offwidth as usize, global.offheight as usize);
    if shape.width > buffer_width || shape.height > buffer_height {
        return Err(RenderError::TooLarge {
            task: task.to_string(),
            height: shape.height,
            width: shape.width,
            buffer_height,
            buffer_width,
        });
    }
    if shape.quality == RenderQuality::Fast {
        let quality = &mut sim.model_mut().vis_mut().quality;
        quality.shadowsize = 0;
        quality.offsamples = 0;
    }
    Ok(())
}

/// An environment that observes its MuJoCo task through a camera: the
/// observation vector is empty and [`Env::frame`] holds the picture.
pub struct PixelObs<E: Env> {
    inner: E,
    spec: EnvSpec,
    camera: usize,
    shape: FrameShape,
    frame: Vec<u8>,
    /// A rendering failure on reset, reported by the next step (a reset
    /// cannot fail).
    pending: Option<String>,
}

impl<E: Env> PixelObs<E> {
    /// Wraps `inner`, drawing frames of `shape` from fixed camera `camera`.
    /// Draws the first frame at once, so a machine without EGL is found
    /// here and not in the middle of training.
    pub fn new(mut inner: E, camera: usize, shape: FrameShape) -> Result<Self, EnvError> {
        let name = inner.spec().name.clone();
        let sim = inner
            .sim_mut()
            .ok_or_else(|| RenderError::NoSimulation { task: name.clone() })?;
        prepare(&name, sim, camera, shape)?;
        let mut spec = inner.spec().clone();
        spec.obs_fields.clear();
        spec.frame = Some(shape);
        let mut env = Self {
            inner,
            spec,
            camera,
            shape,
            frame: vec![0; shape.len()],
            pending: None,
        };
        env.draw()?;
        Ok(env)
    }

    fn draw(&mut self) -> Result<(), RenderError> {
        let name = &self.spec.name;
        let sim = self
            .inner
            .sim_mut()
            .ok_or_else(|| RenderError::NoSimulation { task: name.clone() })?;
        render(name, sim, self.camera, self.shape, &mut self.frame)
    }
}

impl<E: Env> super::wrappers::Wrapper for PixelObs<E> {
    super::wrappers::inner_and_spec!(E);

    fn reset(&mut self, seed: Option<u64>) {
        self.inner.reset(seed);
        self.pending = self.draw().err().map(|e| e.to_string());
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        if let Some(message) = self.pending.take() {
            return Err(EnvError::Render(message));
        }
        let step = self.inner.step(action)?;
        self.draw()?;
        Ok(step)
    }

    /// Empty: the observation is the picture.
    fn observation(&self) -> &[f64] {
        &[]
    }

    fn frame(&self) -> &[u8] {
        &self.frame
    }

    fn set_physics_state(&mut self, state: &PhysicsState) -> Result<(), EnvError> {
        self.inner.set_physics_state(state)?;
        self.draw()?;
        Ok(())
    }
}

/// Writes a picture (height x width x RGB) as a PNG file.
pub fn write_png(path: &std::path::Path, frame: &[u8], shape: FrameShape) -> std::io::Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut encoder = png::Encoder::new(file, shape.width as u32, shape.height as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(std::io::Error::other)?;
    writer.write_image_data(frame).map_err(std::io::Error::other)?;
    writer.finish().map_err(std::io::Error::other)
}

/// Whether this machine can render offscreen; `Err` says why not. Tests
/// that need a renderer skip with this reason.
pub fn availability() -> Result<(), String> {
    let mut env = super::make("dmc/cartpole-balance").map_err(|e| e.to_string())?;
    env.reset(Some(0));
    PixelObs::new(env, 0, FrameShape::square(16))
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_without_a_quality_reads_as_fast_and_qualities_parse_by_name() {
        let old: FrameShape = ron::from_str("(height: 64, width: 64)").unwrap();
        assert_eq!(old, FrameShape::square(64));
        let full: FrameShape = ron::from_str("(height: 8, width: 8, quality: Full)").unwrap();
        assert_eq!(full.quality, RenderQuality::Full);
        assert_eq!("full".parse::<RenderQuality>(), Ok(RenderQuality::Full));
        let err = "pretty".parse::<RenderQuality>().unwrap_err();
        assert!(err.contains("pretty") && err.contains("fast or full"), "{err}");
    }

    /// Runs `body` when this machine renders; otherwise says why it skips.
    fn with_renderer(body: impl FnOnce()) {
        match availability() {
            Ok(()) => body(),
            Err(why) => eprintln!("skipped: no offscreen rendering here ({why})"),
        }
    }

    fn pixel_env(task: &str, size: usize) -> PixelObs<Box<dyn Env>> {
        let mut env = super::super::make(task).unwrap();
        env.reset(Some(0));
        PixelObs::new(env, 0, FrameShape::square(size)).unwrap()
    }

    #[test]
    fn frames_have_the_asked_size_and_follow_the_state() {
        with_renderer(|| {
            let mut env = pixel_env("dmc/cartpole-balance", 64);
            env.reset(Some(3));
            assert_eq!(env.spec().frame, Some(FrameShape::square(64)));
            assert!(env.observation().is_empty() && env.spec().obs_dim() == 0);
            assert_eq!(env.frame().len(), 64 * 64 * 3);
            let first = env.frame().to_vec();
            // Not a blank picture: the skybox, the floor and the cart differ.
            let distinct: std::collections::HashSet<&[u8]> = first.chunks(3).collect();
            assert!(distinct.len() > 20, "only {} colours", distinct.len());
            for _ in 0..20 {
                env.step(&[1.0]).unwrap();
            }
            let moved = env.frame();
            let changed = first.iter().zip(moved).filter(|(a, b)| a != b).count();
            assert!(changed > 50, "only {changed} bytes changed after the cart moved");
        });
    }

    #[test]
    fn the_same_state_draws_the_same_frame() {
        with_renderer(|| {
            let mut a = pixel_env("dmc/cheetah-run", 32);
            let mut b = pixel_env("dmc/cheetah-run", 32);
            a.reset(Some(5));
            b.reset(Some(5));
            for _ in 0..5 {
                a.step(&[0.5; 6]).unwrap();
                b.step(&[0.5; 6]).unwrap();
            }
            assert_eq!(a.frame(), b.frame());
            // Setting the state redraws.
            let state = a.physics_state().unwrap();
            a.step(&[-1.0; 6]).unwrap();
            a.set_physics_state(&state).unwrap();
            assert_eq!(a.frame(), b.frame());
        });
    }

    #[test]
    fn bad_sizes_and_cameras_are_refused_with_the_reason() {
        with_renderer(|| {
            let mut env = super::super::make("dmc/cartpole-balance").unwrap();
            env.reset(Some(0));
            let error = PixelObs::new(env, 0, FrameShape::square(4096)).err().unwrap();
            assert!(
                error.to_string().contains("larger than the offscreen buffer"),
                "{error}"
            );
            let env = super::super::make("dmc/cartpole-balance").unwrap();
            let error = PixelObs::new(env, 9, FrameShape::square(64)).err().unwrap();
            assert!(error.to_string().contains("has no camera 9"), "{error}");
        });
        let env = super::super::make("toy/pendulum").unwrap();
        let error = PixelObs::new(env, 0, FrameShape::square(64)).err().unwrap();
        assert!(error.to_string().contains("no simulation to draw"), "{error}");
    }
}
