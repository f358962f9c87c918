//! [`Pipeline`]: what the node does with each message, without DDS: a BEV frame becomes a
//! costmap grid under the context in force; a context message replaces the context only if it
//! is valid (else the old one stays, and the reason is returned); a mask message replaces the
//! mask if it has the frames' size ([`MaskSlot`]). The patches a context message names are read
//! only inside the [`ContextDir`]. The context is encoded once per change (the fast path's
//! cached context).

use std::path::PathBuf;

use crate::context_dir::ContextDir;
use crate::mask::{MaskFor, MaskSlot};
use std::time::Instant;

use pacer_core::{InputLimits, PreferenceContext};
use pacer_model::fast::{EncodedContext, FastGenerator};
use pacer_model::CostmapModel;

use crate::camera_input::CameraInput;
use crate::convert::{bev_of, mask_of, occupancy_grid, GridGeometry};
use crate::msg::{Image, OccupancyGrid, Time};

/// The model, the context in force and the grid geometry.
pub struct Pipeline {
    model: FastGenerator,
    context: EncodedContext,
    pairs: usize,
    mask: MaskSlot,
    geometry: GridGeometry,
    limits: InputLimits,
    context_dir: ContextDir,
}

/// One processed frame.
#[derive(Debug)]
pub struct Processed {
    /// The grid to publish.
    pub grid: OccupancyGrid,
    /// The costmap it was made of (BEV layout), for the fused map.
    pub costmap: pacer_core::Costmap,
    /// Wall time of conversion + inference + grid, ms.
    pub ms: f64,
    /// Whether the BEV was resized to the network's size.
    pub resized: bool,
    /// Why the mask in force was not applied (its size differs from the frame's).
    pub unmasked: Option<String>,
}

impl Pipeline {
    /// A pipeline of `model` with `context` in force; patch paths of contexts that arrive as
    /// text are relative to `context_dir` and must lie inside it.
    pub fn new(
        model: FastGenerator,
        context: &PreferenceContext,
        geometry: GridGeometry,
        limits: InputLimits,
        context_dir: PathBuf,
    ) -> Result<Self, String> {
        let context_dir = ContextDir::new(&context_dir)?;
        let encoded = encode(&model, context)?;
        Ok(Pipeline {
            model,
            context: encoded,
            pairs: context.len(),
            mask: MaskSlot::default(),
            geometry,
            limits,
            context_dir,
        })
    }

    /// Pairs of the context in force.
    pub fn pairs(&self) -> usize {
        self.pairs
    }

    /// Replaces the context with the YAML `text` (paths relative to the context folder); on
    /// any problem the old context stays and the reason comes back.
    pub fn set_context_yaml(&mut self, text: &str) -> Result<usize, String> {
        let dir = &self.context_dir;
        let ctx = PreferenceContext::from_yaml_text_resolved(
            text,
            dir.root(),
            std::path::Path::new("<context message>"),
            &self.limits,
            &|p| dir.resolve(p),
        )
        .map_err(|e| e.to_string())?;
        self.context = encode(&self.model, &ctx)?;
        self.pairs = ctx.len();
        Ok(self.pairs)
    }

    /// Replaces the mask (mono8, non-zero = valid) if it has the frames' size; else the old
    /// mask stays and the reason comes back.
    pub fn set_mask(&mut self, msg: &Image) -> Result<(), String> {
        let m = mask_of(msg, &self.limits)?;
        if let Some(p) = pacer_model::fit::mask_problem(&m) {
            return Err(p);
        }
        self.mask.offer(msg.width, msg.height, m)
    }

    /// The costmap grid of one BEV frame, stamped with the frame's stamp.
    pub fn process(&self, msg: &Image) -> Result<Processed, String> {
        let t = Instant::now();
        let bev = bev_of(msg, &self.limits)?;
        let (w, h) = bev.dimensions();
        let (valid, unmasked) = match self.mask.for_frame(w, h) {
            MaskFor::Mask(m) => (m.to_vec(), None),
            MaskFor::None => (vec![true; (w * h) as usize], None),
            MaskFor::Mismatch(why) => (vec![true; (w * h) as usize], Some(why)),
        };
        self.cost(bev, valid, unmasked, msg.header.stamp, t)
    }

    /// The costmap grid of one raw camera frame, warped into the BEV by `camera`; the cells
    /// the camera does not see are unknown (-1). The mask topic does not apply: the warp's
    /// mask is the frame's.
    pub fn process_camera(&self, msg: &Image, camera: &CameraInput) -> Result<Processed, String> {
        let t = Instant::now();
        let bev = camera.warp_frame(msg)?;
        self.cost(bev.rgb, bev.valid, None, msg.header.stamp, t)
    }

    /// Inference and the grid of a BEV and its validity; `t` is when the frame was taken up.
    fn cost(
        &self,
        bev: image::RgbImage,
        valid: Vec<bool>,
        unmasked: Option<String>,
        stamp: Time,
        t: Instant,
    ) -> Result<Processed, String> {
        let (w, h) = bev.dimensions();
        let resized = pacer_model::fit::size_rule(w, h)?;
        let fitted = pacer_model::fit_bev(bev, valid).map_err(|e| e.to_string())?;
        let map = self
            .model
            .costmap(&fitted.image, &fitted.valid, &self.context)
            .and_then(|m| fitted.restore(m))
            .map_err(|e| format!("inference failed: {e}"))?;
        let grid = occupancy_grid(&map, stamp, &self.geometry);
        Ok(Processed {
            grid,
            costmap: map,
            ms: t.elapsed().as_secs_f64() * 1e3,
            resized,
            unmasked,
        })
    }
}

fn encode(model: &FastGenerator, ctx: &PreferenceContext) -> Result<EncodedContext, String> {
    model
        .check_context(ctx)
        .map_err(|e| format!("the context does not fit the model: {e}"))?;
    model
        .encode_context(ctx)
        .map_err(|e| format!("cannot encode the context: {e}"))
}
